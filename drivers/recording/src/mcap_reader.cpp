#include <sys/stat.h>
#include <unistd.h>
#include <zstd.h>

#include <cerrno>
#include <cstring>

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

}  // namespace

Reader::Reader(const std::string& path) : name_(path) {
  file_ = std::fopen(path.c_str(), "rb");
  if (file_ == nullptr) {
    throw FormatError(path + ": cannot open (" + std::strerror(errno) + ")", 0);
  }
  struct stat st {};
  if (::fstat(::fileno(file_), &st) != 0 || !S_ISREG(st.st_mode)) {
    std::fclose(file_);
    file_ = nullptr;
    throw FormatError(path + ": not a regular file", 0);
  }
  size_ = static_cast<std::uint64_t>(st.st_size);
  std::array<std::uint8_t, detail::kMagic.size()> magic{};
  if (size_ < magic.size() || std::fread(magic.data(), 1, magic.size(), file_) != magic.size() ||
      magic != detail::kMagic) {
    std::fclose(file_);
    file_ = nullptr;
    throw FormatError(path + ": not an MCAP file (no leading magic 0x89 MCAP0)", 0);
  }
  pos_ = magic.size();
  data_crc_ = detail::crc32_update(0, magic);
}

Reader::Reader(std::vector<std::uint8_t> bytes, std::string name)
    : name_(std::move(name)), bytes_(std::move(bytes)) {
  size_ = bytes_.size();
  if (bytes_.size() < detail::kMagic.size() ||
      !std::equal(detail::kMagic.begin(), detail::kMagic.end(), bytes_.begin())) {
    throw FormatError(name_ + ": not an MCAP file (no leading magic 0x89 MCAP0)", 0);
  }
  pos_ = detail::kMagic.size();
  data_crc_ = detail::crc32_update(0, std::span<const std::uint8_t>(bytes_).first(pos_));
}

Reader::~Reader() {
  if (file_ != nullptr) {
    std::fclose(file_);
  }
}

// The next @p n bytes of the data section (the caller checked they lie inside the file), into
// @p buf when read from a file (its size only grows: no zero-fill per record), counted in the
// data section's CRC.
std::span<const std::uint8_t> Reader::fetch(std::uint64_t n, std::vector<std::uint8_t>& buf) {
  std::span<const std::uint8_t> out;
  if (file_ == nullptr) {
    out = std::span<const std::uint8_t>(bytes_).subspan(static_cast<std::size_t>(pos_),
                                                        static_cast<std::size_t>(n));
  } else {
    if (buf.size() < n) {
      buf.resize(static_cast<std::size_t>(n));
    }
    if (std::fread(buf.data(), 1, static_cast<std::size_t>(n), file_) != n) {
      throw FormatError(name_ + ": read failed at offset " + std::to_string(pos_) +
                            " (the file shrank while being read?)",
                        pos_);
    }
    out = std::span<const std::uint8_t>(buf.data(), static_cast<std::size_t>(n));
  }
  data_crc_ = detail::crc32_update(data_crc_, out);
  pos_ += n;
  return out;
}

void Reader::note_buffers() noexcept {
  const std::uint64_t held =
      record_.capacity() + plain_.capacity() + pending_.capacity() * sizeof(MessageView);
  high_water_ = std::max(high_water_, held);
}

void Reader::read_header() {
  started_ = true;
  if (size_ - pos_ < 9) {
    throw FormatError(name_ + ": header cut off", pos_);
  }
  const std::uint64_t at = pos_;
  In head(fetch(9, record_), at, name_, "Header");
  const std::uint8_t op = head.u8();
  const std::uint64_t len = head.u64();
  if (op != detail::kHeader || len > size_ - pos_) {
    throw FormatError(name_ + ": no Header record after the magic", at);
  }
  In h(fetch(len, record_), at, name_, "Header");
  profile_ = h.str();
  library_ = h.str();
  report_.good_end = pos_;
}

// One top-level record of the data section: a chunk fills pending_ with its checked messages.
void Reader::read_top_level() {
  if (size_ - pos_ < 9) {
    throw FormatError(name_ + ": truncated at offset " + std::to_string(pos_) +
                          " (no DataEnd, summary or footer: the recording was cut off)",
                      pos_);
  }
  const std::uint64_t at = pos_;
  const std::uint32_t crc_before = data_crc_;
  std::array<std::uint8_t, 9> raw{};
  {
    const std::span<const std::uint8_t> h = fetch(9, record_);
    std::copy(h.begin(), h.end(), raw.begin());
  }
  In head(raw, at, name_);
  const std::uint8_t op = head.u8();
  const std::uint64_t len = head.u64();
  if (len > size_ - pos_) {
    throw FormatError(name_ + ": " + opcode_name(op) + " record at offset " + std::to_string(at) +
                          " is cut off (truncated file)",
                      at);
  }
  if (op == detail::kDataEnd) {
    In d(fetch(len, record_), at, name_, "DataEnd");
    const std::uint32_t crc = d.u32();
    if (crc != 0 && crc_before != crc) {
      throw FormatError(
          name_ + ": data section CRC mismatch (DataEnd at offset " + std::to_string(at) + ")", at);
    }
    report_.good_end = pos_;
    check_summary(at);
    report_.complete = true;
    done_ = true;
    return;
  }
  if (op == detail::kFooter) {
    throw FormatError(name_ + ": Footer at offset " + std::to_string(at) + " without DataEnd", at);
  }
  const std::span<const std::uint8_t> body = fetch(len, record_);
  pending_.clear();
  next_pending_ = 0;
  if (op == detail::kChunk) {
    read_chunk(body, at);
  } else {
    // Schemas, channels, metadata, attachments, message indexes, the odd unchunked message
    // (its view points into record_, valid until the next record is read).
    handle_record(op, body, at, name_, false, 0);
  }
  report_.good_end = pos_;
  note_buffers();
}

void Reader::read_chunk(std::span<const std::uint8_t> body, std::uint64_t at) {
  In r(body, at, name_, "Chunk");
  (void)r.u64();  // message start time
  (void)r.u64();  // message end time
  const std::uint64_t size = r.u64();
  const std::uint32_t crc = r.u32();
  const std::string compression = r.str();
  const std::uint64_t n = r.u64();
  const std::span<const std::uint8_t> payload = r.bytes(n);
  const std::string what = name_ + ": Chunk record at offset " + std::to_string(at);
  if (size > kMaxChunkBytes || (compression == "zstd" && size > kMaxRatio * (n + 64))) {
    throw FormatError(what + ": implausible size " + std::to_string(size), at);
  }
  std::span<const std::uint8_t> records;
  if (compression.empty()) {
    if (n != size) {
      throw FormatError(what + ": uncompressed size mismatch", at);
    }
    records = payload;
  } else if (compression == "zstd") {
    if (plain_.size() < size) {
      plain_.resize(static_cast<std::size_t>(size));
    }
    const std::size_t got = ZSTD_decompress(plain_.data(), static_cast<std::size_t>(size),
                                            payload.data(), payload.size());
    if (ZSTD_isError(got) != 0U || got != size) {
      throw FormatError(
          what + ": zstd: " +
              (ZSTD_isError(got) != 0U ? ZSTD_getErrorName(got) : "size differs from the header"),
          at);
    }
    records = std::span<const std::uint8_t>(plain_.data(), static_cast<std::size_t>(size));
  } else {
    throw FormatError(what + ": unsupported compression '" + compression + "'", at);
  }
  if (crc != 0 && detail::crc32_update(0, records) != crc) {
    throw FormatError(what + ": CRC mismatch (corrupted chunk)", at);
  }
  // Every record of the chunk is checked before its first message goes out.
  parse_records(records, at, true, at);
  ++report_.chunks;
}

void Reader::parse_records(std::span<const std::uint8_t> records, std::uint64_t base, bool in_chunk,
                           std::uint64_t chunk_offset) {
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
    const std::span<const std::uint8_t> rec =
        records.subspan(pos + 9, static_cast<std::size_t>(len));
    pos += 9 + static_cast<std::size_t>(len);
    handle_record(op, rec, at, where, in_chunk, chunk_offset);
  }
}

void Reader::handle_record(std::uint8_t op, std::span<const std::uint8_t> rec, std::uint64_t at,
                           std::string_view where, bool in_chunk, std::uint64_t chunk_offset) {
  In r(rec, at, where, opcode_name(op));
  switch (op) {
    case detail::kSchema: {
      Schema s;
      s.id = r.u16();
      s.name = r.str();
      s.encoding = r.str();
      const auto d = r.bytes32();
      s.data.assign(d.begin(), d.end());
      if (s.id == 0) {
        throw FormatError(r.what() + " at offset " + std::to_string(at) + ": schema id 0", at);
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
        throw FormatError(r.what() + " at offset " + std::to_string(at) + ": channel '" + c.topic +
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
        throw FormatError(r.what() + " at offset " + std::to_string(at) + ": unknown channel " +
                              std::to_string(m.channel_id),
                          at);
      }
      pending_.push_back(m);
      break;
    }
    case detail::kChunk:
      if (in_chunk) {
        throw FormatError(r.what() + " at offset " + std::to_string(at) + ": chunk inside a chunk",
                          at);
      }
      break;  // top-level chunks are read by read_chunk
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
      if (crc != 0 && detail::crc32_update(0, rec.first(covered)) != crc) {
        throw FormatError(
            r.what() + " at offset " + std::to_string(at) + " ('" + a.name + "'): CRC mismatch",
            at);
      }
      attachments_.push_back(std::move(a));
      break;
    }
    case detail::kHeader:
    case detail::kFooter:
      throw FormatError(r.what() + " at offset " + std::to_string(at) + ": not allowed here", at);
    default:
      break;  // message indexes and records of later versions: skipped, as the spec says
  }
}

bool Reader::next(MessageView& m) {
  try {
    while (next_pending_ >= pending_.size()) {
      if (done_) {
        return false;
      }
      if (!started_) {
        read_header();
      }
      read_top_level();
    }
  } catch (...) {
    done_ = true;
    pending_.clear();
    next_pending_ = 0;
    throw;
  }
  m = pending_[next_pending_++];
  ++report_.messages;
  return true;
}

ReadReport Reader::read(const std::function<void(const MessageView&)>& on_message, ReadMode mode) {
  MessageView m;
  try {
    while (next(m)) {
      on_message(m);
    }
  } catch (const FormatError& e) {
    if (mode == ReadMode::kStrict) {
      throw;
    }
    report_.complete = false;
    report_.problem = e.what();
  }
  return report_;
}

void Reader::check_summary(std::uint64_t data_end) {
  const std::size_t tail = 9 + 20 + detail::kMagic.size();
  if (size_ < data_end + tail) {
    throw FormatError(name_ + ": no footer after the data section (truncated)", data_end);
  }
  // Bytes at an offset after the data section: the rest is read with pread (memory: a view).
  auto at = [&](std::uint64_t off, std::size_t n) -> std::span<const std::uint8_t> {
    if (file_ == nullptr) {
      return std::span<const std::uint8_t>(bytes_).subspan(static_cast<std::size_t>(off), n);
    }
    if (record_.size() < n) {
      record_.resize(n);
    }
    std::size_t got = 0;
    while (got < n) {
      const ssize_t k =
          ::pread(::fileno(file_), record_.data() + got, n - got, static_cast<off_t>(off + got));
      if (k <= 0) {
        throw FormatError(name_ + ": read failed at offset " + std::to_string(off + got), off);
      }
      got += static_cast<std::size_t>(k);
    }
    return {record_.data(), n};
  };
  const std::uint64_t footer = size_ - tail;
  {
    const auto magic = at(size_ - detail::kMagic.size(), detail::kMagic.size());
    if (!std::equal(detail::kMagic.begin(), detail::kMagic.end(), magic.begin())) {
      throw FormatError(name_ +
                            ": summary or footer cut off after the data section (truncated; "
                            "the data up to offset " +
                            std::to_string(data_end) + " is intact)",
                        size_ - detail::kMagic.size());
    }
  }
  In f(at(footer, 29), footer, name_, "Footer");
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
  if (summary_start != 0 && crc != 0) {
    // The summary CRC in pieces: a long recording's chunk indexes need not fit one buffer.
    constexpr std::uint64_t kPiece = 1U << 16;
    std::uint32_t c = 0;
    for (std::uint64_t off = summary_start; off < footer + 25; off += kPiece) {
      c = detail::crc32_update(
          c, at(off, static_cast<std::size_t>(std::min(kPiece, footer + 25 - off))));
    }
    if (c != crc) {
      throw FormatError(name_ + ": summary CRC mismatch", summary_start);
    }
  }
  note_buffers();
}

}  // namespace linetrack::drivers::mcap
