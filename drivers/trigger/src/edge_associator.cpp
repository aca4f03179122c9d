#include "linetrack/drivers/trigger/trigger.hpp"

namespace linetrack::drivers {

void EdgeAssociator::reset() noexcept {
  pulse_head_ = pulse_count_ = edge_head_ = edge_count_ = 0;
  stats_ = TriggerStats{};
}

void EdgeAssociator::add_pulse_rt(std::int64_t tick, std::chrono::nanoseconds planned,
                                  std::chrono::nanoseconds fired) noexcept {
  ++stats_.pulses;
  if (pulse_count_ == kCapacity) {
    // Nobody takes the events: the oldest goes, counted (the newest matters to the loop).
    pulse_head_ = (pulse_head_ + 1) % kCapacity;
    --pulse_count_;
    ++stats_.dropped;
  }
  TriggerEvent& e = pulses_[(pulse_head_ + pulse_count_) % kCapacity];
  e = TriggerEvent{};
  e.tick = tick;
  e.planned = planned;
  e.fired = fired;
  e.exposure_delay = config_.exposure_delay;
  ++pulse_count_;
}

void EdgeAssociator::add_edge_rt(std::chrono::nanoseconds stamp) noexcept {
  ++stats_.edges;
  if (!config_.strobe_wired) {
    ++stats_.extra_edges;
    return;
  }
  if (edge_count_ == kCapacity) {
    edge_head_ = (edge_head_ + 1) % kCapacity;
    --edge_count_;
    ++stats_.extra_edges;  // an edge storm: far more edges than pulses
  }
  edges_[(edge_head_ + edge_count_) % kCapacity] = stamp;
  ++edge_count_;
}

bool EdgeAssociator::try_take_rt(std::chrono::nanoseconds now, TriggerEvent& event) noexcept {
  if (pulse_count_ == 0) {
    // Edges with no pulse fired yet (or after the last one's window): extra once they are
    // older than any window could reach back.
    while (edge_count_ > 0 && edges_[edge_head_] + config_.delivery < now - config_.window_end) {
      edge_head_ = (edge_head_ + 1) % kCapacity;
      --edge_count_;
      ++stats_.extra_edges;
    }
    return false;
  }
  TriggerEvent& p = pulses_[pulse_head_];
  if (config_.strobe_wired) {
    const std::chrono::nanoseconds begin = p.fired + config_.window_begin;
    const std::chrono::nanoseconds end = p.fired + config_.window_end;
    while (edge_count_ > 0 && edges_[edge_head_] < begin) {
      edge_head_ = (edge_head_ + 1) % kCapacity;
      --edge_count_;
      ++stats_.extra_edges;
    }
    if (edge_count_ > 0 && edges_[edge_head_] < end) {
      p.has_strobe = true;
      p.strobe = edges_[edge_head_];
      edge_head_ = (edge_head_ + 1) % kCapacity;
      --edge_count_;
      ++stats_.associated;
    } else if (now < end + config_.delivery) {
      return false;  // the window is still open (or its edge still on the way)
    } else {
      ++stats_.missing_edges;
    }
  }
  event = p;
  pulse_head_ = (pulse_head_ + 1) % kCapacity;
  --pulse_count_;
  return true;
}

}  // namespace linetrack::drivers
