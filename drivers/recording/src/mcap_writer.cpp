#include <zstd.h>

#include <algorithm>
#include <stdexcept>

#include "linetrack/drivers/mcap/mcap.hpp"
#include "mcap_bytes.hpp"

namespace linetrack::drivers::mcap {

using detail::Out;

namespace {

std::vector<std::uint8_t> record(std::uint8_t opcode, const std::vector<std::uint8_t>& body) {
  std::vector<std::uint8_t> r;
  r.reserve(body.size() + 9);
  Out o(r);
  o.u8(opcode);
  o.u64(body.size());
  o.raw(body);
  return r;
}

std::vector<std::uint8_t> schema_body(const Schema& s) {
  std::vector<std::uint8_t> b;
  Out o(b);
  o.u16(s.id);
  o.str(s.name);
  o.str(s.encoding);
  o.bytes32(s.data);
  return b;
}

std::vector<std::uint8_t> channel_body(const Channel& c) {
  std::vector<std::uint8_t> b;
  Out o(b);
  o.u16(c.id);
  o.u16(c.schema_id);
  o.str(c.topic);
  o.str(c.message_encoding);
  o.map(c.metadata);
  return b;
}

}  // namespace

Writer::Writer(const std::string& path, const WriterOptions& options)
    : path_(path), options_(options) {
  file_ = std::fopen(path.c_str(), "wb");
  if (file_ == nullptr) {
    throw std::runtime_error(path + ": cannot create the recording");
  }
  write_raw(detail::kMagic);
  std::vector<std::uint8_t> h;
  Out o(h);
  o.str(options_.profile);
  o.str(options_.library);
  write_raw(record(detail::kHeader, h));
  std::fflush(file_);
}

Writer::~Writer() {
  try {
    close();
  } catch (...) {  // NOLINT(bugprone-empty-catch): a destructor must not throw; close() reports
  }
  ZSTD_freeCCtx(cctx_);  // accepts nullptr
}

void Writer::write_raw(std::span<const std::uint8_t> bytes) {
  if (std::fwrite(bytes.data(), 1, bytes.size(), file_) != bytes.size()) {
    throw std::runtime_error(path_ + ": write failed (disk full?)");
  }
  offset_ += bytes.size();
  data_crc_ = detail::crc32_update(data_crc_, bytes);
}

std::uint16_t Writer::add_schema(const std::string& name, const std::string& encoding,
                                 std::span<const std::uint8_t> data) {
  Schema s;
  s.id = static_cast<std::uint16_t>(schemas_.size() + 1);  // 0 means "no schema"
  s.name = name;
  s.encoding = encoding;
  s.data.assign(data.begin(), data.end());
  write_raw(record(detail::kSchema, schema_body(s)));
  schemas_.push_back(std::move(s));
  return schemas_.back().id;
}

std::uint16_t Writer::add_channel(const std::string& topic, std::uint16_t schema_id,
                                  const std::string& message_encoding,
                                  const KeyValueMap& metadata) {
  Channel c;
  c.id = static_cast<std::uint16_t>(channels_.size());
  c.schema_id = schema_id;
  c.topic = topic;
  c.message_encoding = message_encoding;
  c.metadata = metadata;
  write_raw(record(detail::kChannel, channel_body(c)));
  channels_.push_back(std::move(c));
  return channels_.back().id;
}

void Writer::write_message(std::uint16_t channel_id, std::uint32_t sequence, std::uint64_t log_time,
                           std::uint64_t publish_time, std::span<const std::uint8_t> data) {
  write_message(channel_id, sequence, log_time, publish_time, data, {});
}

void Writer::write_message(std::uint16_t channel_id, std::uint32_t sequence, std::uint64_t log_time,
                           std::uint64_t publish_time, std::span<const std::uint8_t> head,
                           std::span<const std::uint8_t> tail) {
  if (channel_id >= channels_.size()) {
    throw std::logic_error("mcap::Writer: message on an unknown channel");
  }
  if (chunk_.empty()) {
    chunk_start_time_ = log_time;
    chunk_end_time_ = log_time;
  }
  chunk_start_time_ = std::min(chunk_start_time_, log_time);
  chunk_end_time_ = std::max(chunk_end_time_, log_time);
  chunk_index_[channel_id].emplace_back(log_time, chunk_.size());
  Out o(chunk_);
  o.u8(detail::kMessage);
  o.u64(2 + 4 + 8 + 8 + head.size() + tail.size());
  o.u16(channel_id);
  o.u32(sequence);
  o.u64(log_time);
  o.u64(publish_time);
  o.raw(head);
  o.raw(tail);
  if (message_count_ == 0) {
    start_time_ = log_time;
    end_time_ = log_time;
  }
  start_time_ = std::min(start_time_, log_time);
  end_time_ = std::max(end_time_, log_time);
  ++message_count_;
  ++channel_counts_[channel_id];
  if (chunk_.size() >= options_.chunk_size) {
    flush_chunk();
  }
}

void Writer::flush_chunk() {
  if (chunk_.empty()) {
    return;
  }
  // The compression context and the buffers live as long as the writer: a fresh context and
  // fresh megabyte buffers per chunk cost more in page faults and zeroing than zstd itself
  // (perf, full-frame recording).
  std::string compression;
  std::span<const std::uint8_t> payload = chunk_;
  if (options_.compression == Compression::kZstd) {
    if (cctx_ == nullptr) {
      cctx_ = ZSTD_createCCtx();
      if (cctx_ == nullptr) {
        throw std::runtime_error(path_ + ": zstd: cannot create a compression context");
      }
    }
    const std::size_t bound = ZSTD_compressBound(chunk_.size());
    if (compressed_.size() < bound) {
      compressed_.resize(bound);
    }
    const std::size_t n = ZSTD_compressCCtx(cctx_, compressed_.data(), compressed_.size(),
                                            chunk_.data(), chunk_.size(), options_.zstd_level);
    if (ZSTD_isError(n) != 0U) {
      throw std::runtime_error(path_ + ": zstd: " + ZSTD_getErrorName(n));
    }
    payload = std::span<const std::uint8_t>(compressed_).first(n);
    compression = "zstd";
  }
  // One buffer, one write: the chunk and its message indexes reach the file together.
  out_.clear();
  Out o(out_);
  o.u8(detail::kChunk);
  o.u64(8 + 8 + 8 + 4 + 4 + compression.size() + 8 + payload.size());
  o.u64(chunk_start_time_);
  o.u64(chunk_end_time_);
  o.u64(chunk_.size());
  o.u32(detail::crc32_update(0, chunk_));
  o.str(compression);
  o.u64(payload.size());
  o.raw(payload);
  ChunkIndexEntry ci;
  ci.start_time = chunk_start_time_;
  ci.end_time = chunk_end_time_;
  ci.offset = offset_;
  ci.length = out_.size();
  ci.compressed_size = payload.size();
  ci.uncompressed_size = chunk_.size();
  for (auto& [channel, entries] : chunk_index_) {
    if (entries.empty()) {
      continue;  // a channel of an earlier chunk (the map keeps its vectors for reuse)
    }
    ci.index_offsets[channel] = offset_ + out_.size();
    o.u8(detail::kMessageIndex);
    o.u64(2 + 4 + entries.size() * 16);
    o.u16(channel);
    o.u32(static_cast<std::uint32_t>(entries.size() * 16));
    for (const auto& [t, off] : entries) {
      o.u64(t);
      o.u64(off);
    }
    entries.clear();
  }
  ci.index_length = offset_ + out_.size() - ci.offset - ci.length;
  write_raw(out_);
  if (std::fflush(file_) != 0) {
    throw std::runtime_error(path_ + ": flush failed");
  }
  chunk_indexes_.push_back(std::move(ci));
  chunk_.clear();
}

void Writer::write_metadata(const Metadata& metadata) {
  flush_chunk();
  std::vector<std::uint8_t> b;
  Out o(b);
  o.str(metadata.name);
  o.map(metadata.metadata);
  const std::vector<std::uint8_t> r = record(detail::kMetadata, b);
  metadata_indexes_.push_back({offset_, r.size(), 0, 0, 0, metadata.name, ""});
  write_raw(r);
}

void Writer::write_attachment(const Attachment& a) {
  flush_chunk();
  std::vector<std::uint8_t> b;
  Out o(b);
  o.u64(a.log_time);
  o.u64(a.create_time);
  o.str(a.name);
  o.str(a.media_type);
  o.u64(a.data.size());
  o.raw(a.data);
  o.u32(detail::crc32_update(0, b));
  const std::vector<std::uint8_t> r = record(detail::kAttachment, b);
  attachment_indexes_.push_back(
      {offset_, r.size(), a.log_time, a.create_time, a.data.size(), a.name, a.media_type});
  write_raw(r);
}

void Writer::close() {
  if (closed_) {
    return;
  }
  closed_ = true;
  flush_chunk();
  {
    std::vector<std::uint8_t> b;
    Out o(b);
    o.u32(data_crc_);
    write_raw(record(detail::kDataEnd, b));
  }
  const std::uint64_t summary_start = offset_;
  std::vector<std::uint8_t> summary;
  std::vector<std::uint8_t> offsets;
  auto group = [&](std::uint8_t opcode, const std::vector<std::vector<std::uint8_t>>& bodies) {
    if (bodies.empty()) {
      return;
    }
    const std::uint64_t start = summary_start + summary.size();
    for (const auto& body : bodies) {
      Out(summary).raw(record(opcode, body));
    }
    std::vector<std::uint8_t> so;
    Out o(so);
    o.u8(opcode);
    o.u64(start);
    o.u64(summary_start + summary.size() - start);
    Out(offsets).raw(record(detail::kSummaryOffset, so));
  };
  {
    std::vector<std::vector<std::uint8_t>> bodies;
    for (const Schema& s : schemas_) {
      bodies.push_back(schema_body(s));
    }
    group(detail::kSchema, bodies);
  }
  {
    std::vector<std::vector<std::uint8_t>> bodies;
    for (const Channel& c : channels_) {
      bodies.push_back(channel_body(c));
    }
    group(detail::kChannel, bodies);
  }
  {
    std::vector<std::uint8_t> b;
    Out o(b);
    o.u64(message_count_);
    o.u16(static_cast<std::uint16_t>(schemas_.size()));
    o.u32(static_cast<std::uint32_t>(channels_.size()));
    o.u32(static_cast<std::uint32_t>(attachment_indexes_.size()));
    o.u32(static_cast<std::uint32_t>(metadata_indexes_.size()));
    o.u32(static_cast<std::uint32_t>(chunk_indexes_.size()));
    o.u64(start_time_);
    o.u64(end_time_);
    std::vector<std::uint8_t> counts;
    Out c(counts);
    for (const auto& [channel, n] : channel_counts_) {
      c.u16(channel);
      c.u64(n);
    }
    o.bytes32(counts);
    group(detail::kStatistics, {b});
  }
  {
    std::vector<std::vector<std::uint8_t>> bodies;
    for (const ChunkIndexEntry& ci : chunk_indexes_) {
      std::vector<std::uint8_t> b;
      Out o(b);
      o.u64(ci.start_time);
      o.u64(ci.end_time);
      o.u64(ci.offset);
      o.u64(ci.length);
      std::vector<std::uint8_t> m;
      Out mo(m);
      for (const auto& [channel, off] : ci.index_offsets) {
        mo.u16(channel);
        mo.u64(off);
      }
      o.bytes32(m);
      o.u64(ci.index_length);
      o.str(options_.compression == Compression::kZstd ? "zstd" : "");
      o.u64(ci.compressed_size);
      o.u64(ci.uncompressed_size);
      bodies.push_back(std::move(b));
    }
    group(detail::kChunkIndex, bodies);
  }
  {
    std::vector<std::vector<std::uint8_t>> bodies;
    for (const IndexEntry& e : attachment_indexes_) {
      std::vector<std::uint8_t> b;
      Out o(b);
      o.u64(e.offset);
      o.u64(e.length);
      o.u64(e.log_time);
      o.u64(e.create_time);
      o.u64(e.data_size);
      o.str(e.name);
      o.str(e.media_type);
      bodies.push_back(std::move(b));
    }
    group(detail::kAttachmentIndex, bodies);
  }
  {
    std::vector<std::vector<std::uint8_t>> bodies;
    for (const IndexEntry& e : metadata_indexes_) {
      std::vector<std::uint8_t> b;
      Out o(b);
      o.u64(e.offset);
      o.u64(e.length);
      o.str(e.name);
      bodies.push_back(std::move(b));
    }
    group(detail::kMetadataIndex, bodies);
  }
  const std::uint64_t offsets_start = summary_start + summary.size();
  std::vector<std::uint8_t> tail = summary;
  Out(tail).raw(offsets);
  // Footer: the summary CRC covers the summary, the summary offsets and the footer up to (not
  // including) the CRC field itself.
  std::vector<std::uint8_t> footer;
  Out f(footer);
  f.u8(detail::kFooter);
  f.u64(8 + 8 + 4);
  f.u64(summary_start);
  f.u64(offsets.empty() ? 0 : offsets_start);
  Out(tail).raw(footer);
  const std::uint32_t crc = detail::crc32_update(0, tail);
  Out t(tail);
  t.u32(crc);
  t.raw(detail::kMagic);
  write_raw(tail);
  if (std::fclose(file_) != 0) {
    file_ = nullptr;
    throw std::runtime_error(path_ + ": close failed");
  }
  file_ = nullptr;
}

}  // namespace linetrack::drivers::mcap
