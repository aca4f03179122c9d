#include <zstd.h>

#include <fstream>
#include <iterator>

#include "linetrack/drivers/mcap/mcap.hpp"
#include "mcap_bytes.hpp"

namespace linetrack::drivers::mcap {

using detail::In;

namespace {

// A chunk may not claim more than this uncompressed (and no more than this ratio over its
// compressed size): corrupt sizes must not make the reader allocate gigabytes.
constexpr std::uint64_t kMaxChunkBytes = 1ULL << 30;
constexpr std::uint64_t kMaxRatio = 4096;

const char* opcode_name(std::uint8_t op) {
  switch (op) {
    case detail::kHeader:
      return "Header";
    case detail::kFooter:
      return "Footer";
    case detail::kSchema:
      return "Schema";
    case detail::kChannel:
      return "Channel";
    case detail::kMessage:
      return "Message";
    case detail::kChunk:
      return "Chunk";
    case detail::kMessageIndex:
      return "MessageIndex";
    case detail::kChunkIndex:
      return "ChunkIndex";
    case detail::kAttachment:
      return "Attachment";
    case detail::kAttachmentIndex:
      return "AttachmentIndex";
    case detail::kStatistics:
      return "Statistics";
    case detail::kMetadata:
      return "Metadata";
    case detail::kMetadataIndex:
      return "MetadataIndex";
    case detail::kSummaryOffset:
      return "SummaryOffset";
    case detail::kDataEnd:
      return "DataEnd";
    default:
      return "unknown";
  }
}

std::vector<std::uint8_t> slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    throw FormatError(path + ": cannot open", 0);
  }
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

}  // namespace

Reader::Reader(const std::string& path) : Reader(slurp(path), path) {}

Reader::Reader(std::vector<std::uint8_t> bytes, std::string name)
    : name_(std::move(name)), bytes_(std::move(bytes)) {
  if (bytes_.size() < detail::kMagic.size() ||
      !std::equal(detail::kMagic.begin(), detail::kMagic.end(), bytes_.begin())) {
    throw FormatError(name_ + ": not an MCAP file (no leading magic 0x89 MCAP0)", 0);
  }
}

void Reader::read_records(std::span<const std::uint8_t> records, std::uint64_t base, bool in_chunk,
                          std::uint64_t chunk_offset,
                          const std::function<void(const MessageView&)>& on_message,
                          ReadReport& report) {
  std::size_t pos = 0;
  const std::string where =
      in_chunk ? name_ + ": chunk at offset " + std::to_string(chunk_offset) : name_;
  while (pos < records.size()) {
    if (records.size() - pos < 9) {
      throw FormatError(where + ": record header cut off at offset " + std::to_string(base + pos),
                        base + pos);
    }
    In head(records.subspan(pos, 9), base + pos, where);
    const std::uint8_t op = head.u8();
    const std::uint64_t len = head.u64();
    if (len > records.size() - pos - 9) {
      throw FormatError(where + ": " + opcode_name(op) + " record at offset " +
                            std::to_string(base + pos) + " claims " + std::to_string(len) +
                            " bytes, only " + std::to_string(records.size() - pos - 9) +
                            " remain (truncated)",
                        base + pos);
    }
    const std::uint64_t at = base + pos;
    const std::string what = where + ": " + opcode_name(op) + " record";
    In r(records.subspan(pos + 9, static_cast<std::size_t>(len)), at, what);
    pos += 9 + static_cast<std::size_t>(len);
    switch (op) {
      case detail::kSchema: {
        Schema s;
        s.id = r.u16();
        s.name = r.str();
        s.encoding = r.str();
        const auto d = r.bytes32();
        s.data.assign(d.begin(), d.end());
        if (s.id == 0) {
          throw FormatError(what + " at offset " + std::to_string(at) + ": schema id 0", at);
        }
        schemas_[s.id] = std::move(s);
        break;
      }
      case detail::kChannel: {
        Channel c;
        c.id = r.u16();
        c.schema_id = r.u16();
        c.topic = r.str();
        c.message_encoding = r.str();
        c.metadata = r.map();
        if (c.schema_id != 0 && schemas_.count(c.schema_id) == 0) {
          throw FormatError(what + " at offset " + std::to_string(at) + ": channel '" + c.topic +
                                "' names unknown schema " + std::to_string(c.schema_id),
                            at);
        }
        channels_[c.id] = std::move(c);
        break;
      }
      case detail::kMessage: {
        MessageView m;
        m.channel_id = r.u16();
        m.sequence = r.u32();
        m.log_time = r.u64();
        m.publish_time = r.u64();
        m.data = r.rest();
        m.chunk_offset = chunk_offset;
        if (channels_.count(m.channel_id) == 0) {
          throw FormatError(what + " at offset " + std::to_string(at) + ": unknown channel " +
                                std::to_string(m.channel_id),
                            at);
        }
        ++report.messages;
        on_message(m);
        break;
      }
      case detail::kChunk: {
        if (in_chunk) {
          throw FormatError(what + " at offset " + std::to_string(at) + ": chunk inside a chunk",
                            at);
        }
        (void)r.u64();  // message start time
        (void)r.u64();  // message end time
        const std::uint64_t size = r.u64();
        const std::uint32_t crc = r.u32();
        const std::string compression = r.str();
        const std::uint64_t n = r.u64();
        const std::span<const std::uint8_t> payload = r.bytes(n);
        if (size > kMaxChunkBytes || (compression == "zstd" && size > kMaxRatio * (n + 64))) {
          throw FormatError(what + " at offset " + std::to_string(at) + ": implausible size " +
                                std::to_string(size),
                            at);
        }
        std::vector<std::uint8_t> plain;
        std::span<const std::uint8_t> records_of_chunk;
        if (compression.empty()) {
          if (n != size) {
            throw FormatError(
                what + " at offset " + std::to_string(at) + ": uncompressed size mismatch", at);
          }
          records_of_chunk = payload;
        } else if (compression == "zstd") {
          plain.resize(static_cast<std::size_t>(size));
          const std::size_t got =
              ZSTD_decompress(plain.data(), plain.size(), payload.data(), payload.size());
          if (ZSTD_isError(got) != 0U || got != size) {
            throw FormatError(what + " at offset " + std::to_string(at) + ": zstd: " +
                                  (ZSTD_isError(got) != 0U ? ZSTD_getErrorName(got)
                                                           : "size differs from the header"),
                              at);
          }
          records_of_chunk = plain;
        } else {
          throw FormatError(what + " at offset " + std::to_string(at) +
                                ": unsupported compression '" + compression + "'",
                            at);
        }
        if (crc != 0 && detail::crc32_update(0, records_of_chunk) != crc) {
          throw FormatError(
              what + " at offset " + std::to_string(at) + ": CRC mismatch (corrupted chunk)", at);
        }
        // Messages of the chunk go out only once the whole chunk has been checked.
        std::vector<MessageView> pending;
        ReadReport inner;
        read_records(
            records_of_chunk, at, true, at, [&](const MessageView& m) { pending.push_back(m); },
            inner);
        for (const MessageView& m : pending) {
          ++report.messages;
          on_message(m);
        }
        ++report.chunks;
        break;
      }
      case detail::kMetadata: {
        Metadata m;
        m.name = r.str();
        m.metadata = r.map();
        metadata_.push_back(std::move(m));
        break;
      }
      case detail::kAttachment: {
        Attachment a;
        a.log_time = r.u64();
        a.create_time = r.u64();
        a.name = r.str();
        a.media_type = r.str();
        const auto d = r.bytes(r.u64());
        a.data.assign(d.begin(), d.end());
        const std::size_t covered = r.pos();
        const std::uint32_t crc = r.u32();
        if (crc != 0 && detail::crc32_update(0, records.subspan(pos - static_cast<std::size_t>(len),
                                                                covered)) != crc) {
          throw FormatError(
              what + " at offset " + std::to_string(at) + " ('" + a.name + "'): CRC mismatch", at);
        }
        attachments_.push_back(std::move(a));
        break;
      }
      case detail::kHeader:
      case detail::kFooter:
        throw FormatError(what + " at offset " + std::to_string(at) + ": not allowed here", at);
      default:
        break;  // message indexes and records of later versions: skipped, as the spec says
    }
  }
}

ReadReport Reader::read(const std::function<void(const MessageView&)>& on_message, ReadMode mode) {
  schemas_.clear();
  channels_.clear();
  metadata_.clear();
  attachments_.clear();
  ReadReport report;
  const std::span<const std::uint8_t> all(bytes_);
  std::uint64_t pos = detail::kMagic.size();
  try {
    // Header.
    if (all.size() - pos < 9) {
      throw FormatError(name_ + ": header cut off", pos);
    }
    {
      In head(all.subspan(pos, 9), pos, name_ + ": Header record");
      const std::uint8_t op = head.u8();
      const std::uint64_t len = head.u64();
      if (op != detail::kHeader || len > all.size() - pos - 9) {
        throw FormatError(name_ + ": no Header record after the magic", pos);
      }
      In h(all.subspan(pos + 9, len), pos, name_ + ": Header record");
      profile_ = h.str();
      library_ = h.str();
      pos += 9 + len;
    }
    report.good_end = pos;
    // Data section, one top-level record at a time so a damaged one leaves the ones before.
    while (true) {
      if (all.size() - pos < 9) {
        throw FormatError(name_ + ": truncated at offset " + std::to_string(pos) +
                              " (no DataEnd, summary or footer: the recording was cut off)",
                          pos);
      }
      In head(all.subspan(pos, 9), pos, name_);
      const std::uint8_t op = head.u8();
      const std::uint64_t len = head.u64();
      if (len > all.size() - pos - 9) {
        throw FormatError(name_ + ": " + opcode_name(op) + " record at offset " +
                              std::to_string(pos) + " is cut off (truncated file)",
                          pos);
      }
      if (op == detail::kDataEnd) {
        In d(all.subspan(pos + 9, len), pos, name_ + ": DataEnd record");
        const std::uint32_t crc = d.u32();
        if (crc != 0 && detail::crc32_update(0, all.subspan(0, pos)) != crc) {
          throw FormatError(
              name_ + ": data section CRC mismatch (DataEnd at offset " + std::to_string(pos) + ")",
              pos);
        }
        const std::uint64_t end = pos;
        pos += 9 + len;
        report.good_end = pos;
        check_summary(end, report);
        report.complete = true;
        return report;
      }
      if (op == detail::kFooter) {
        throw FormatError(name_ + ": Footer at offset " + std::to_string(pos) + " without DataEnd",
                          pos);
      }
      read_records(all.subspan(pos, 9 + len), pos, false, 0, on_message, report);
      pos += 9 + len;
      report.good_end = pos;
    }
  } catch (const FormatError& e) {
    if (mode == ReadMode::kStrict) {
      throw;
    }
    report.complete = false;
    report.problem = e.what();
    return report;
  }
}

void Reader::check_summary(std::uint64_t data_end, ReadReport& report) {
  (void)report;
  const std::span<const std::uint8_t> all(bytes_);
  const std::size_t tail = 9 + 20 + detail::kMagic.size();
  if (all.size() < data_end + tail) {
    throw FormatError(name_ + ": no footer after the data section (truncated)", data_end);
  }
  const std::uint64_t footer = all.size() - tail;
  if (!std::equal(detail::kMagic.begin(), detail::kMagic.end(),
                  all.begin() + static_cast<std::ptrdiff_t>(all.size() - detail::kMagic.size()))) {
    throw FormatError(name_ +
                          ": summary or footer cut off after the data section (truncated; "
                          "the data up to offset " +
                          std::to_string(data_end) + " is intact)",
                      all.size() - detail::kMagic.size());
  }
  In f(all.subspan(footer, 29), footer, name_ + ": Footer record");
  if (f.u8() != detail::kFooter || f.u64() != 20) {
    throw FormatError(name_ +
                          ": no Footer record before the trailing magic (truncated or "
                          "damaged summary)",
                      footer);
  }
  const std::uint64_t summary_start = f.u64();
  const std::uint64_t offsets_start = f.u64();
  const std::uint32_t crc = f.u32();
  if (summary_start != 0 &&
      (summary_start < data_end || summary_start > footer ||
       (offsets_start != 0 && (offsets_start < summary_start || offsets_start > footer)))) {
    throw FormatError(name_ + ": footer points outside the summary section", footer);
  }
  if (summary_start != 0 && crc != 0 &&
      detail::crc32_update(0, all.subspan(summary_start, footer + 25 - summary_start)) != crc) {
    throw FormatError(name_ + ": summary CRC mismatch", summary_start);
  }
}

}  // namespace linetrack::drivers::mcap
