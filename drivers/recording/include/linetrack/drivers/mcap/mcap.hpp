#pragma once
/// @file
/// A small MCAP (https://mcap.dev/spec, major version 0) writer and reader: the recording format
/// of `linetrack run --record` and the input of `linetrack replay`. Chunked, zstd-compressed,
/// indexed (message indexes, chunk indexes, statistics, summary offsets), CRC-checked.
///
/// Not RT: both allocate and do file I/O. They run in the recorder thread and in replay. The
/// reader streams (memory bounded by the largest chunk); the writer holds one chunk and the
/// summary's index entries (a few hundred bytes per chunk).
///
/// @par Damage
/// The writer completes every chunk with one write() and flushes it, so a crash or kill -9 while
/// recording loses at most the chunk being filled. The reader checks every record's length
/// against the file, every chunk's CRC and size, every message's channel; in
/// ReadMode::kStrict it throws FormatError at the first problem, naming the record and its
/// offset; in ReadMode::kRecover it delivers everything before the first bad chunk and reports
/// where and why it stopped (what `linetrack record-fix` uses).

#include <cstdint>
#include <cstdio>
#include <functional>
#include <map>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

struct ZSTD_CCtx_s;  // zstd.h: typedef struct ZSTD_CCtx_s ZSTD_CCtx

namespace linetrack::drivers::mcap {

/// Bad input: not MCAP, truncated, corrupted, inconsistent. what() names the file, the record
/// and its byte offset.
class FormatError : public std::runtime_error {
 public:
  FormatError(const std::string& what, std::uint64_t offset)
      : std::runtime_error(what), offset_(offset) {}
  [[nodiscard]] std::uint64_t offset() const noexcept { return offset_; }

 private:
  std::uint64_t offset_;
};

using KeyValueMap = std::map<std::string, std::string>;

struct Schema {
  std::uint16_t id = 0;
  std::string name;
  std::string encoding;
  std::vector<std::uint8_t> data;
};

struct Channel {
  std::uint16_t id = 0;
  std::uint16_t schema_id = 0;
  std::string topic;
  std::string message_encoding;
  KeyValueMap metadata;
};

struct Metadata {
  std::string name;
  KeyValueMap metadata;
};

struct Attachment {
  std::uint64_t log_time = 0;
  std::uint64_t create_time = 0;
  std::string name;
  std::string media_type;
  std::vector<std::uint8_t> data;
};

/// A message as the reader hands it out; @p data is valid during the callback only.
struct MessageView {
  std::uint16_t channel_id = 0;
  std::uint32_t sequence = 0;
  std::uint64_t log_time = 0;
  std::uint64_t publish_time = 0;
  std::span<const std::uint8_t> data;
  std::uint64_t chunk_offset = 0;  ///< file offset of the chunk holding it
};

enum class Compression : std::uint8_t { kNone, kZstd };

struct WriterOptions {
  std::string profile;  ///< "" : no well-known profile (custom schemas)
  std::string library = "linetrack";
  Compression compression = Compression::kZstd;
  /// Level 1: on our recordings (noisy camera rows and frames, doubles) both faster and smaller
  /// than zstd's default 3, measured: 20 s sim-fast rows 14.7 vs 15.8 MB, 10 s of full frames
  /// 95.7 vs 107.2 MB at two thirds of the CPU time.
  int zstd_level = 1;
  std::size_t chunk_size = 1U << 20;  ///< uncompressed bytes after which a chunk is completed
};

class Writer {
 public:
  /// Creates @p path (truncating it). Throws std::runtime_error when it cannot.
  Writer(const std::string& path, const WriterOptions& options);
  ~Writer();
  Writer(const Writer&) = delete;
  Writer& operator=(const Writer&) = delete;

  std::uint16_t add_schema(const std::string& name, const std::string& encoding,
                           std::span<const std::uint8_t> data);
  std::uint16_t add_channel(const std::string& topic, std::uint16_t schema_id,
                            const std::string& message_encoding, const KeyValueMap& metadata = {});
  void write_message(std::uint16_t channel_id, std::uint32_t sequence, std::uint64_t log_time,
                     std::uint64_t publish_time, std::span<const std::uint8_t> data);
  /// The same, the message's data given in two parts (e.g. a CDR header and an image's pixels,
  /// which then are copied once, into the chunk).
  void write_message(std::uint16_t channel_id, std::uint32_t sequence, std::uint64_t log_time,
                     std::uint64_t publish_time, std::span<const std::uint8_t> head,
                     std::span<const std::uint8_t> tail);
  void write_metadata(const Metadata& metadata);
  void write_attachment(const Attachment& attachment);
  /// Completes the chunk being filled (if any) and flushes it to the file.
  void flush_chunk();
  /// Writes the last chunk, the summary and the footer. Idempotent; the destructor calls it.
  void close();
  [[nodiscard]] std::uint64_t bytes_written() const noexcept { return offset_; }

 private:
  struct ChunkIndexEntry {
    std::uint64_t start_time = 0;
    std::uint64_t end_time = 0;
    std::uint64_t offset = 0;
    std::uint64_t length = 0;
    std::map<std::uint16_t, std::uint64_t> index_offsets;
    std::uint64_t index_length = 0;
    std::uint64_t compressed_size = 0;
    std::uint64_t uncompressed_size = 0;
  };
  struct IndexEntry {
    std::uint64_t offset = 0;
    std::uint64_t length = 0;
    std::uint64_t log_time = 0;
    std::uint64_t create_time = 0;
    std::uint64_t data_size = 0;
    std::string name;
    std::string media_type;
  };
  void write_raw(std::span<const std::uint8_t> bytes);

  std::string path_;
  WriterOptions options_;
  std::FILE* file_ = nullptr;
  std::uint64_t offset_ = 0;
  std::uint32_t data_crc_ = 0;
  bool closed_ = false;
  std::vector<Schema> schemas_;
  std::vector<Channel> channels_;
  // The chunk being filled: its records, and per channel the (log time, offset) of each message.
  std::vector<std::uint8_t> chunk_;
  std::map<std::uint16_t, std::vector<std::pair<std::uint64_t, std::uint64_t>>> chunk_index_;
  // Reused for every chunk (see flush_chunk).
  ZSTD_CCtx_s* cctx_ = nullptr;
  std::vector<std::uint8_t> compressed_;
  std::vector<std::uint8_t> out_;
  std::uint64_t chunk_start_time_ = 0;
  std::uint64_t chunk_end_time_ = 0;
  std::vector<ChunkIndexEntry> chunk_indexes_;
  std::vector<IndexEntry> metadata_indexes_;
  std::vector<IndexEntry> attachment_indexes_;
  std::map<std::uint16_t, std::uint64_t> channel_counts_;
  std::uint64_t message_count_ = 0;
  std::uint64_t start_time_ = 0;
  std::uint64_t end_time_ = 0;
};

enum class ReadMode : std::uint8_t { kStrict, kRecover };

/// What a read found.
struct ReadReport {
  bool complete = false;  ///< footer, summary and trailing magic present and consistent
  std::uint64_t chunks = 0;
  std::uint64_t messages = 0;
  /// kRecover: end of the last good record before the damage (the file is intact up to here).
  std::uint64_t good_end = 0;
  std::string problem;  ///< empty when complete; else what stopped the read, with its offset
};

/// Reads a recording as a stream: one top-level record at a time, a chunk decompressed into a
/// buffer reused for the next one, so the memory held is bounded by the largest record and
/// chunk, whatever the file's length (buffered_high_water() says how much it held at most).
/// Messages come either pulled one by one (next()) or pushed (read()).
class Reader {
 public:
  /// Opens @p path and checks the leading magic; reads nothing more. Throws FormatError when it
  /// cannot be opened or is not an MCAP file at all.
  explicit Reader(const std::string& path);
  /// From bytes (tests, the fuzzer); @p name is used in messages.
  Reader(std::vector<std::uint8_t> bytes, std::string name);
  ~Reader();
  Reader(const Reader&) = delete;
  Reader& operator=(const Reader&) = delete;

  /// The next message of the data section, in file order; a chunk's messages only once the
  /// whole chunk has been checked (size, zstd, CRC, every record). @p m.data is valid until the
  /// next call. False once the data section has ended and the summary and footer were checked.
  /// Throws FormatError at the first problem, naming the record and its offset; report() then
  /// says where the intact part ends.
  bool next(MessageView& m);

  /// Visits the data section in file order over next(). kRecover: stops at the first problem
  /// and reports it (ReadReport::problem, good_end) instead of throwing.
  ReadReport read(const std::function<void(const MessageView&)>& on_message,
                  ReadMode mode = ReadMode::kStrict);

  /// What has been read so far (complete once next() returned false).
  [[nodiscard]] const ReadReport& report() const noexcept { return report_; }
  [[nodiscard]] const std::string& name() const noexcept { return name_; }
  /// The file's size and the offset read up to: progress.
  [[nodiscard]] std::uint64_t size() const noexcept { return size_; }
  [[nodiscard]] std::uint64_t position() const noexcept { return pos_; }
  /// The most bytes the reader held at once in its buffers (a record as read, a chunk
  /// decompressed, the table of a chunk's messages): bounded by the largest chunk, not the file.
  [[nodiscard]] std::uint64_t buffered_high_water() const noexcept { return high_water_; }

  /// Schemas, channels, metadata and attachments seen so far (all of them at the end).
  [[nodiscard]] const std::map<std::uint16_t, Schema>& schemas() const noexcept { return schemas_; }
  [[nodiscard]] const std::map<std::uint16_t, Channel>& channels() const noexcept {
    return channels_;
  }
  [[nodiscard]] const std::vector<Metadata>& metadata() const noexcept { return metadata_; }
  [[nodiscard]] const std::vector<Attachment>& attachments() const noexcept { return attachments_; }
  [[nodiscard]] const std::string& library() const noexcept { return library_; }
  [[nodiscard]] const std::string& profile() const noexcept { return profile_; }

 private:
  std::span<const std::uint8_t> fetch(std::uint64_t n, std::vector<std::uint8_t>& buf);
  void read_header();
  void read_top_level();
  void parse_records(std::span<const std::uint8_t> records, std::uint64_t base, bool in_chunk,
                     std::uint64_t chunk_offset);
  void handle_record(std::uint8_t op, std::span<const std::uint8_t> rec, std::uint64_t at,
                     std::string_view where, bool in_chunk, std::uint64_t chunk_offset);
  void read_chunk(std::span<const std::uint8_t> body, std::uint64_t at);
  void check_summary(std::uint64_t data_end);
  void note_buffers() noexcept;

  std::string name_;
  std::FILE* file_ = nullptr;
  std::vector<std::uint8_t> bytes_;  // the whole file, when read from memory
  std::uint64_t size_ = 0;
  std::uint64_t pos_ = 0;       // offset of the next byte of the data section to read
  std::uint32_t data_crc_ = 0;  // CRC-32 of every byte before pos_
  bool started_ = false;
  bool done_ = false;
  std::vector<std::uint8_t> record_;  // the top-level record being read
  std::vector<std::uint8_t> plain_;   // its chunk, decompressed
  std::vector<MessageView> pending_;  // the checked chunk's messages, handed out in order
  std::size_t next_pending_ = 0;
  std::uint64_t high_water_ = 0;
  ReadReport report_;
  std::string profile_;
  std::string library_;
  std::map<std::uint16_t, Schema> schemas_;
  std::map<std::uint16_t, Channel> channels_;
  std::vector<Metadata> metadata_;
  std::vector<Attachment> attachments_;
};

}  // namespace linetrack::drivers::mcap
