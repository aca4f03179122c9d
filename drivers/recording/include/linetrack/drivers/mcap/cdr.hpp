#pragma once
/// @file
/// Little-endian CDR (the ROS 2 "cdr" message encoding, XCDR1 plain) for the recording's
/// messages: a 4-byte encapsulation header, then the fields in order, each primitive aligned to
/// its size relative to the end of the header; strings and sequences carry a uint32 length.
/// Standard viewers decode it with the ros2msg schema text stored beside each channel.
/// Not RT (the writer appends to a vector).

#include <array>
#include <cstdint>
#include <cstring>
#include <span>
#include <string>
#include <type_traits>
#include <vector>

#include "linetrack/drivers/mcap/mcap.hpp"

namespace linetrack::drivers::mcap {

class CdrWriter {
 public:
  CdrWriter() { buf_ = {0x00, 0x01, 0x00, 0x00}; }  // CDR_LE
  template <class T>
  CdrWriter& put(T v) {
    static_assert(std::is_arithmetic_v<T>);
    align(sizeof(T));
    append(&v, sizeof(T));
    return *this;
  }
  CdrWriter& boolean(bool v) { return put<std::uint8_t>(v ? 1 : 0); }
  CdrWriter& string(const std::string& s) {
    put<std::uint32_t>(static_cast<std::uint32_t>(s.size() + 1));
    append(s.data(), s.size());
    buf_.push_back(0);
    return *this;
  }
  template <class T, std::size_t N>
  CdrWriter& array(const std::array<T, N>& a) {
    for (const T& v : a) {
      put(v);
    }
    return *this;
  }
  template <class T>
  CdrWriter& sequence(std::span<const T> s) {
    put<std::uint32_t>(static_cast<std::uint32_t>(s.size()));
    if constexpr (sizeof(T) == 1) {
      append(s.data(), s.size());
    } else {
      for (const T& v : s) {
        put(v);
      }
    }
    return *this;
  }
  [[nodiscard]] const std::vector<std::uint8_t>& bytes() const noexcept { return buf_; }
  void clear() { buf_.resize(4); }

 private:
  // resize + memcpy: GCC 12 at -O3 reports a false stringop-overflow on vector::insert.
  void append(const void* p, std::size_t n) {
    const std::size_t old = buf_.size();
    buf_.resize(old + n);
    if (n != 0) {
      std::memcpy(buf_.data() + old, p, n);
    }
  }
  void align(std::size_t n) {
    while ((buf_.size() - 4) % n != 0) {
      buf_.push_back(0);
    }
  }
  std::vector<std::uint8_t> buf_;
};

/// Reads what CdrWriter wrote; a read past the end or a bad header throws FormatError naming
/// @p what (the channel and message) and the field's byte position.
class CdrReader {
 public:
  /// Names the message on failure: describe(context), called only then (a reader per message
  /// on the replay's path costs no string).
  using Describe = std::string (*)(const void* context);

  CdrReader(std::span<const std::uint8_t> data, std::string what)
      : d_(data), what_(std::move(what)) {
    check_header();
  }
  CdrReader(std::span<const std::uint8_t> data, Describe describe, const void* context)
      : d_(data), describe_(describe), context_(context) {
    check_header();
  }
  template <class T>
  T get() {
    static_assert(std::is_arithmetic_v<T>);
    while ((pos_ - 4) % sizeof(T) != 0) {
      ++pos_;
    }
    need(sizeof(T));
    T v;
    std::memcpy(&v, d_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return v;
  }
  bool boolean() { return get<std::uint8_t>() != 0; }
  std::string string() {
    const auto n = get<std::uint32_t>();
    need(n);
    if (n == 0 || d_[pos_ + n - 1] != 0) {
      fail("string without terminator");
    }
    std::string s(reinterpret_cast<const char*>(d_.data() + pos_), n - 1);
    pos_ += n;
    return s;
  }
  template <class T, std::size_t N>
  void array(std::array<T, N>& a) {
    for (T& v : a) {
      v = get<T>();
    }
  }
  /// A sequence of at most @p max elements.
  template <class T>
  std::vector<T> sequence(std::size_t max) {
    const auto n = get<std::uint32_t>();
    if (n > max) {
      fail("sequence of " + std::to_string(n) + " elements, at most " + std::to_string(max) +
           " expected");
    }
    std::vector<T> v(n);
    for (T& x : v) {
      x = get<T>();
    }
    return v;
  }
  /// A sequence of at most @p out.size() elements into @p out (no allocation); its length.
  template <class T>
  std::size_t sequence_into(std::span<T> out) {
    const auto n = get<std::uint32_t>();
    if (n > out.size()) {
      fail("sequence of " + std::to_string(n) + " elements, at most " + std::to_string(out.size()) +
           " expected");
    }
    for (std::size_t i = 0; i < n; ++i) {
      out[i] = get<T>();
    }
    return n;
  }
  /// A byte sequence as a view into the message.
  std::span<const std::uint8_t> byte_sequence() {
    const auto n = get<std::uint32_t>();
    need(n);
    auto s = d_.subspan(pos_, n);
    pos_ += n;
    return s;
  }
  [[noreturn]] void fail(const std::string& why) const {
    throw FormatError((describe_ != nullptr ? describe_(context_) : what_) + ": " + why +
                          " at byte " + std::to_string(pos_),
                      pos_);
  }

 private:
  void check_header() {
    if (d_.size() < 4 || d_[0] != 0x00 || d_[1] != 0x01) {
      fail("not little-endian CDR (encapsulation header)");
    }
    pos_ = 4;
  }
  void need(std::size_t n) const {
    if (n > d_.size() - pos_) {
      fail("message too short (" + std::to_string(d_.size()) + " bytes)");
    }
  }
  std::span<const std::uint8_t> d_;
  std::string what_;
  Describe describe_ = nullptr;
  const void* context_ = nullptr;
  std::size_t pos_ = 0;
};

}  // namespace linetrack::drivers::mcap
