// The MCAP writer and reader: round trip, and every kind of damage the reader must name.
#include "linetrack/drivers/mcap/mcap.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>

#include "linetrack/drivers/mcap/cdr.hpp"

namespace linetrack::drivers::mcap {
namespace {

using ::testing::HasSubstr;

std::string temp(const std::string& name) {
  return (std::filesystem::temp_directory_path() /
          ("linetrack_mcap_" + std::to_string(::getpid()) + "_" + name))
      .string();
}

std::vector<std::uint8_t> slurp(const std::string& f) {
  std::ifstream in(f, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// Three channels, 300 messages of varying size over several chunks; payload = f(channel, i).
std::vector<std::uint8_t> payload(std::uint16_t ch, std::uint32_t i) {
  std::vector<std::uint8_t> p(static_cast<std::size_t>(16 + (i * 37 + ch * 11) % 900));
  for (std::size_t k = 0; k < p.size(); ++k) {
    p[k] = static_cast<std::uint8_t>(k * 13 + i * 7 + ch);
  }
  return p;
}

std::string write_sample(const std::string& name, Compression compression) {
  const std::string f = temp(name);
  WriterOptions o;
  o.compression = compression;
  o.chunk_size = 16 * 1024;
  Writer w(f, o);
  const std::string text = "int64 a\n";
  const auto s = w.add_schema("t/msg/A", "ros2msg",
                              std::span<const std::uint8_t>(
                                  reinterpret_cast<const std::uint8_t*>(text.data()), text.size()));
  for (int c = 0; c < 3; ++c) {
    (void)w.add_channel("/c" + std::to_string(c), s, "cdr", {{"k", std::to_string(c)}});
  }
  w.write_metadata({"meta", {{"a", "1"}, {"b", "two"}}});
  Attachment a;
  a.name = "config.yaml";
  a.media_type = "application/yaml";
  a.data = {'x', ':', ' ', '1'};
  w.write_attachment(a);
  for (std::uint32_t i = 0; i < 300; ++i) {
    const auto ch = static_cast<std::uint16_t>(i % 3);
    w.write_message(ch, i / 3, 1000 + i, 1000 + i, payload(ch, i));
  }
  w.close();
  return f;
}

struct Seen {
  std::vector<MessageView> meta;
  std::vector<std::vector<std::uint8_t>> data;
};

Seen read_all(Reader& r, ReadMode mode, ReadReport* report = nullptr) {
  Seen s;
  const ReadReport rep = r.read(
      [&](const MessageView& m) {
        s.meta.push_back(m);
        s.data.emplace_back(m.data.begin(), m.data.end());
      },
      mode);
  if (report != nullptr) {
    *report = rep;
  }
  return s;
}

TEST(Mcap, RoundTripWithAndWithoutCompression) {
  for (const Compression c : {Compression::kZstd, Compression::kNone}) {
    const std::string f = write_sample(c == Compression::kZstd ? "zstd" : "plain", c);
    Reader r(f);
    ReadReport rep;
    const Seen s = read_all(r, ReadMode::kStrict, &rep);
    EXPECT_TRUE(rep.complete);
    EXPECT_GT(rep.chunks, 3U);
    ASSERT_EQ(s.meta.size(), 300U);
    for (std::uint32_t i = 0; i < 300; ++i) {
      const auto ch = static_cast<std::uint16_t>(i % 3);
      EXPECT_EQ(s.meta[i].channel_id, ch);
      EXPECT_EQ(s.meta[i].sequence, i / 3);
      EXPECT_EQ(s.meta[i].log_time, 1000 + i);
      EXPECT_EQ(s.data[i], payload(ch, i)) << "message " << i;
    }
    ASSERT_EQ(r.channels().size(), 3U);
    EXPECT_EQ(r.channels().at(2).topic, "/c2");
    EXPECT_EQ(r.channels().at(2).metadata.at("k"), "2");
    EXPECT_EQ(r.schemas().at(1).name, "t/msg/A");
    ASSERT_EQ(r.metadata().size(), 1U);
    EXPECT_EQ(r.metadata()[0].metadata.at("b"), "two");
    ASSERT_EQ(r.attachments().size(), 1U);
    EXPECT_EQ(r.attachments()[0].data, (std::vector<std::uint8_t>{'x', ':', ' ', '1'}));
    std::filesystem::remove(f);
  }
}

TEST(Mcap, NotMcapIsRefusedAtOnce) {
  EXPECT_THROW(Reader(std::vector<std::uint8_t>{1, 2, 3}, "junk"), FormatError);
  EXPECT_THROW(Reader(temp("does-not-exist")), FormatError);
}

// Cut the file at every 97th byte: strict reading names a truncation, recovery delivers exactly
// the messages of the complete chunks before the cut, never more, never garbage.
TEST(Mcap, TruncatedFilesAreNamedAndRecoveredUpToTheLastGoodChunk) {
  const std::string f = write_sample("trunc", Compression::kZstd);
  const std::vector<std::uint8_t> all = slurp(f);
  Reader full(all, "full");
  const Seen reference = read_all(full, ReadMode::kStrict);
  std::size_t recovered_some = 0;
  for (std::size_t cut = 8; cut < all.size() - 1; cut += 97) {
    Reader r(std::vector<std::uint8_t>(all.begin(), all.begin() + static_cast<long>(cut)),
             "part.mcap");
    try {
      (void)read_all(r, ReadMode::kStrict);
      ADD_FAILURE() << "cut at " << cut << " read as complete";
    } catch (const FormatError& e) {
      EXPECT_THAT(e.what(), ::testing::ContainsRegex("truncated|cut off")) << "cut " << cut;
      EXPECT_LE(e.offset(), cut);
    }
    Reader r2(std::vector<std::uint8_t>(all.begin(), all.begin() + static_cast<long>(cut)),
              "part.mcap");
    ReadReport rep;
    const Seen s = read_all(r2, ReadMode::kRecover, &rep);
    EXPECT_FALSE(rep.complete);
    EXPECT_FALSE(rep.problem.empty());
    EXPECT_LE(rep.good_end, cut);
    ASSERT_LE(s.meta.size(), reference.meta.size());
    for (std::size_t i = 0; i < s.meta.size(); ++i) {
      ASSERT_EQ(s.data[i], reference.data[i]) << "cut " << cut << " message " << i;
    }
    recovered_some += s.meta.empty() ? 0 : 1;
  }
  EXPECT_GT(recovered_some, 10U);
  std::filesystem::remove(f);
}

// Flip bytes inside the chunks: every flip is detected (CRC, zstd or a bad record), never read
// as data, and the error names an offset inside the file.
TEST(Mcap, CorruptedChunksAreDetected) {
  const std::string f = write_sample("corrupt", Compression::kZstd);
  const std::vector<std::uint8_t> all = slurp(f);
  std::mt19937_64 rng(3);
  // Chunk payloads sit after the header/schema/channel records: flip in the middle region.
  std::uniform_int_distribution<std::size_t> where(all.size() / 4, all.size() * 3 / 4);
  int detected = 0;
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<std::uint8_t> bad = all;
    const std::size_t at = where(rng);
    bad[at] ^= static_cast<std::uint8_t>(1U << (trial % 8));
    Reader r(bad, "flipped");
    try {
      const Seen s = read_all(r, ReadMode::kStrict);
      // A flip in a message index or a log time still reads; the payloads must be intact.
      Reader ok(all, "ok");
      const Seen ref = read_all(ok, ReadMode::kStrict);
      ASSERT_EQ(s.data.size(), ref.data.size());
      for (std::size_t i = 0; i < s.data.size(); ++i) {
        ASSERT_EQ(s.data[i], ref.data[i]) << "flip at " << at << " changed message " << i;
      }
    } catch (const FormatError& e) {
      ++detected;
      EXPECT_LT(e.offset(), all.size()) << e.what();
    }
  }
  EXPECT_GT(detected, 150) << "of 200 flips";
}

TEST(Mcap, CrcMismatchIsReportedByName) {
  const std::string f = write_sample("crc", Compression::kNone);
  std::vector<std::uint8_t> bad = slurp(f);
  // In an uncompressed chunk the payload bytes are the message bytes: change one, and only the
  // chunk CRC can tell.
  const std::vector<std::uint8_t> p = payload(1, 1);
  const auto it = std::search(bad.begin(), bad.end(), p.begin(), p.end());
  ASSERT_NE(it, bad.end());
  *(it + 5) ^= 0x40;
  Reader r(bad, "crc");
  try {
    (void)read_all(r, ReadMode::kStrict);
    FAIL() << "read a chunk with a wrong CRC";
  } catch (const FormatError& e) {
    EXPECT_THAT(e.what(), HasSubstr("CRC mismatch"));
    EXPECT_THAT(e.what(), HasSubstr("Chunk record at offset"));
  }
}

TEST(Cdr, RoundTripAlignsLikeRos2) {
  CdrWriter w;
  w.put<std::uint8_t>(7).put<double>(1.5).put<std::int16_t>(-3).string("mono8");
  const std::array<std::int16_t, 3> rows{1, 2, 3};
  w.sequence<std::int16_t>(std::span<const std::int16_t>(rows)).put<std::uint32_t>(9);
  // header 4 | u8 @0 | pad to 8 | f64 @8 | i16 @16 | pad | u32 len @20 | "mono8\0" @24..29 |
  // pad | u32 count @32 | 3 x i16 @36..41 | pad | u32 @44
  EXPECT_EQ(w.bytes().size(), 4U + 48U);
  CdrReader r(w.bytes(), "test");
  EXPECT_EQ(r.get<std::uint8_t>(), 7);
  EXPECT_EQ(r.get<double>(), 1.5);
  EXPECT_EQ(r.get<std::int16_t>(), -3);
  EXPECT_EQ(r.string(), "mono8");
  EXPECT_EQ(r.sequence<std::int16_t>(10), (std::vector<std::int16_t>{1, 2, 3}));
  EXPECT_EQ(r.get<std::uint32_t>(), 9U);
  EXPECT_THROW((void)r.get<std::uint8_t>(), FormatError);
  CdrReader r2(w.bytes(), "test");
  (void)r2.get<std::uint8_t>();
  (void)r2.get<double>();
  (void)r2.get<std::int16_t>();
  (void)r2.string();
  EXPECT_THROW((void)r2.sequence<std::int16_t>(2), FormatError);  // longer than allowed
}

}  // namespace
}  // namespace linetrack::drivers::mcap
