#pragma once
// Little-endian encoding of MCAP's primitive fields, and a bounds-checked cursor to read them.

#include <libdeflate.h>

#include <array>
#include <cstdint>
#include <cstring>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "linetrack/drivers/mcap/mcap.hpp"

namespace linetrack::drivers::mcap::detail {

enum Opcode : std::uint8_t {
  kHeader = 0x01,
  kFooter = 0x02,
  kSchema = 0x03,
  kChannel = 0x04,
  kMessage = 0x05,
  kChunk = 0x06,
  kMessageIndex = 0x07,
  kChunkIndex = 0x08,
  kAttachment = 0x09,
  kAttachmentIndex = 0x0A,
  kStatistics = 0x0B,
  kMetadata = 0x0C,
  kMetadataIndex = 0x0D,
  kSummaryOffset = 0x0E,
  kDataEnd = 0x0F,
};

inline constexpr std::array<std::uint8_t, 8> kMagic = {0x89, 'M', 'C', 'A', 'P', '0', '\r', '\n'};

inline std::uint32_t crc32_update(std::uint32_t crc, std::span<const std::uint8_t> bytes) {
  // libdeflate's crc32 is zlib's CRC-32 (ISO-HDLC, the one MCAP specifies), carry-less
  // multiplied where the CPU can: a recording's chunks are checked at memory speed, not at
  // zlib's ~1 GB/s (which took a third of a replay).
  return libdeflate_crc32(crc, bytes.data(), bytes.size());
}

/// Appends fields to a byte buffer.
class Out {
 public:
  explicit Out(std::vector<std::uint8_t>& buf) : buf_(buf) {}
  // resize + memcpy rather than insert: GCC 12 at -O3 reports a false stringop-overflow on
  // vector::insert of small arrays.
  void append(const void* p, std::size_t n) {
    const std::size_t old = buf_.size();
    buf_.resize(old + n);
    if (n != 0) {
      std::memcpy(buf_.data() + old, p, n);
    }
  }
  template <class T>
  void put(T v) {
    append(&v, sizeof(T));  // x86-64 and aarch64 hosts are little-endian
  }
  void u8(std::uint8_t v) { buf_.push_back(v); }
  void u16(std::uint16_t v) { put(v); }
  void u32(std::uint32_t v) { put(v); }
  void u64(std::uint64_t v) { put(v); }
  void str(const std::string& s) {
    u32(static_cast<std::uint32_t>(s.size()));
    append(s.data(), s.size());
  }
  void bytes32(std::span<const std::uint8_t> b) {
    u32(static_cast<std::uint32_t>(b.size()));
    append(b.data(), b.size());
  }
  void raw(std::span<const std::uint8_t> b) { append(b.data(), b.size()); }
  void map(const KeyValueMap& m) {
    std::vector<std::uint8_t> inner;
    Out o(inner);
    for (const auto& [k, v] : m) {
      o.str(k);
      o.str(v);
    }
    bytes32(inner);
  }
  [[nodiscard]] std::size_t size() const { return buf_.size(); }

 private:
  std::vector<std::uint8_t>& buf_;
};

/// Reads fields from a span; any read past the end throws FormatError naming @p where, the
/// record (@p record, e.g. "Chunk") and its absolute offset. The names are views: the caller
/// keeps them alive, so a cursor costs no allocation (one per record on the replay's path).
class In {
 public:
  In(std::span<const std::uint8_t> b, std::uint64_t base, std::string_view where,
     const char* record = nullptr)
      : b_(b), base_(base), where_(where), record_(record) {}
  template <class T>
  T get() {
    need(sizeof(T));
    T v;
    std::memcpy(&v, b_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return v;
  }
  std::uint8_t u8() { return get<std::uint8_t>(); }
  std::uint16_t u16() { return get<std::uint16_t>(); }
  std::uint32_t u32() { return get<std::uint32_t>(); }
  std::uint64_t u64() { return get<std::uint64_t>(); }
  std::string str() {
    const std::uint32_t n = u32();
    need(n);
    std::string s(reinterpret_cast<const char*>(b_.data() + pos_), n);
    pos_ += n;
    return s;
  }
  std::span<const std::uint8_t> bytes(std::uint64_t n) {
    need(n);
    auto s = b_.subspan(pos_, static_cast<std::size_t>(n));
    pos_ += static_cast<std::size_t>(n);
    return s;
  }
  std::span<const std::uint8_t> bytes32() { return bytes(u32()); }
  std::span<const std::uint8_t> rest() { return bytes(b_.size() - pos_); }
  KeyValueMap map() {
    const std::span<const std::uint8_t> inner = bytes32();
    In in(inner, base_ + pos_ - inner.size(), where_, record_);
    KeyValueMap m;
    while (!in.at_end()) {
      std::string k = in.str();
      m[std::move(k)] = in.str();
    }
    return m;
  }
  [[nodiscard]] bool at_end() const { return pos_ == b_.size(); }
  [[nodiscard]] std::size_t pos() const { return pos_; }
  /// "<where>: <record> record" (or "<where>"): for messages of the caller's own checks.
  [[nodiscard]] std::string what() const {
    std::string w(where_);
    if (record_ != nullptr) {
      w += ": ";
      w += record_;
      w += " record";
    }
    return w;
  }

 private:
  void need(std::uint64_t n) const {
    if (n > b_.size() - pos_) {
      throw FormatError(what() + " at offset " + std::to_string(base_) + ": field at +" +
                            std::to_string(pos_) + " needs " + std::to_string(n) +
                            " bytes, record has " + std::to_string(b_.size() - pos_) + " left",
                        base_ + pos_);
    }
  }
  std::span<const std::uint8_t> b_;
  std::size_t pos_ = 0;
  std::uint64_t base_;
  std::string_view where_;
  const char* record_;
};

}  // namespace linetrack::drivers::mcap::detail
