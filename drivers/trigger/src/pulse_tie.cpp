#include "linetrack/drivers/trigger/pulse_tie.hpp"

#include <algorithm>

namespace linetrack::drivers {

void PulseTie::reset() noexcept {
  head_ = 0;
  count_ = 0;
  last_tick_ = -1;
  stats_ = PulseTieStats{};
}

void PulseTie::add_pulse_rt(const TriggerEvent& event) noexcept {
  ring_[head_] = Entry{event, false};
  head_ = (head_ + 1) % kCapacity;
  count_ = count_ < kCapacity ? count_ + 1 : kCapacity;
  ++stats_.pulses;
}

bool PulseTie::tie_rt(FrameInfo& info) noexcept {
  if (info.device_mono.count() == 0) {
    ++stats_.unstamped;
    return false;
  }
  const std::chrono::nanoseconds exposure = info.device_mono - config_.stamp_delay;
  Entry* match = nullptr;
  std::size_t matches = 0;
  std::int64_t error = 0;
  for (std::size_t i = 0; i < count_; ++i) {
    Entry& e = ring_[(head_ + kCapacity - 1 - i) % kCapacity];
    const std::int64_t d = (exposure - e.event.exposure()).count();
    if ((d < 0 ? -d : d) <= config_.max_error.count()) {
      ++matches;
      match = &e;
      error = d;
    }
  }
  if (matches == 0) {
    ++stats_.no_pulse;
    return false;
  }
  if (matches > 1) {
    ++stats_.ambiguous;
    return false;
  }
  if (match->used) {
    ++stats_.pulse_taken;
    return false;
  }
  match->used = true;
  info.trigger_stamp = match->event.exposure();
  info.trigger_tick = match->event.tick;
  last_tick_ = match->event.tick;
  ++stats_.tied;
  const std::int64_t magnitude = error < 0 ? -error : error;
  stats_.sum_error_ns += magnitude;
  stats_.max_error_ns = std::max(stats_.max_error_ns, magnitude);
  return true;
}

void PulseTiedCamera::reset() noexcept {
  tie_.reset();
  observed_head_ = 0;
  observed_count_ = 0;
}

void PulseTiedCamera::poll_trigger_rt() noexcept {
  if (trigger_ == nullptr) {
    return;
  }
  TriggerEvent e;
  while (trigger_->try_take_rt(e) == DriverStatus::kOk) {
    tie_.add_pulse_rt(e);
    observed_[(observed_head_ + observed_count_) % kObserved] = e;
    if (observed_count_ < kObserved) {
      ++observed_count_;
    } else {
      observed_head_ = (observed_head_ + 1) % kObserved;  // the oldest unread is dropped
    }
  }
}

DriverStatus PulseTiedCamera::try_take_frame_rt(FrameInfo& info) noexcept {
  poll_trigger_rt();
  FrameInfo f;
  const DriverStatus s = inner_.try_take_frame_rt(f);
  if (s != DriverStatus::kOk) {
    return s;
  }
  if (!tie_.tie_rt(f)) {
    return DriverStatus::kNoData;  // not used (counted by the tie); the loop's missing-frame rule
  }
  info = f;
  return DriverStatus::kOk;
}

DriverStatus PulseTiedCamera::try_take_pulse_rt(TriggerEvent& event) noexcept {
  if (observed_count_ == 0) {
    return DriverStatus::kNoData;
  }
  event = observed_[observed_head_];
  observed_head_ = (observed_head_ + 1) % kObserved;
  --observed_count_;
  return DriverStatus::kOk;
}

}  // namespace linetrack::drivers
