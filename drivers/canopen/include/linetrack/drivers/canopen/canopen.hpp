#pragma once
/// @file
/// CANopen (CiA 301) and the CiA 402 drive profile as far as the master and the drive simulator
/// use them: COB-IDs of the predefined connection set, NMT, expedited SDO, EMCY, heartbeat, the
/// CiA 402 state machine. Plain functions on frames; RT-safe unless noted.

#include <cstdint>
#include <optional>

#include "linetrack/drivers/can/can_bus.hpp"

namespace linetrack::drivers::canopen {

using can::CanFrame;

// Predefined connection set (CiA 301): function code base + node id.
inline constexpr std::uint32_t kNmt = 0x000;
inline constexpr std::uint32_t kSync = 0x080;
inline constexpr std::uint32_t kEmcyBase = 0x080;
inline constexpr std::uint32_t kTpdo1Base = 0x180;
inline constexpr std::uint32_t kTpdo2Base = 0x280;
inline constexpr std::uint32_t kRpdo1Base = 0x200;
inline constexpr std::uint32_t kSdoTxBase = 0x580;  ///< server -> client (replies)
inline constexpr std::uint32_t kSdoRxBase = 0x600;  ///< client -> server (requests)
inline constexpr std::uint32_t kHeartbeatBase = 0x700;

enum class NmtCommand : std::uint8_t {
  kStart = 0x01,
  kStop = 0x02,
  kPreOperational = 0x80,
  kResetNode = 0x81,
  kResetCommunication = 0x82,
};

/// Heartbeat / boot-up states (CiA 301).
enum class NmtState : std::uint8_t {
  kBootUp = 0x00,
  kStopped = 0x04,
  kOperational = 0x05,
  kPreOperational = 0x7F,
};

// CiA 402 objects.
inline constexpr std::uint16_t kControlword = 0x6040;
inline constexpr std::uint16_t kStatusword = 0x6041;
inline constexpr std::uint16_t kModesOfOperation = 0x6060;
inline constexpr std::uint16_t kPositionDemand = 0x6062;  ///< position demand value (counts)
inline constexpr std::uint16_t kPositionActual = 0x6064;
inline constexpr std::uint16_t kVelocityDemand = 0x606B;  ///< velocity demand value (counts/s)
inline constexpr std::uint16_t kTargetPosition = 0x607A;
inline constexpr std::uint16_t kQuickStopOption = 0x605A;      ///< quick stop option code
inline constexpr std::uint16_t kFaultReactionOption = 0x605E;  ///< fault reaction option code
inline constexpr std::uint16_t kQuickStopDecel = 0x6085;       ///< counts/s^2
inline constexpr std::uint16_t kInterpolationPeriod = 0x60C2;
inline constexpr std::uint16_t kHeartbeatProducer = 0x1017;
/// CiA 301 synchronous window length (UNSIGNED32, us): a synchronous TPDO is sent, and a
/// synchronous RPDO taken, only inside this window after its SYNC; outside it the TPDO is not
/// sent and the RPDO is discarded. What ties a report and a setpoint to one period.
inline constexpr std::uint16_t kSyncWindowLength = 0x1007;
/// Manufacturer-specific (like the setpoint-loss objects of real CSP drives): periods a drive
/// in CSP extrapolates the last setpoint with its last velocity when no new setpoint came for a
/// period (SYNC or RPDO missing); after them it brakes on the quick-stop deceleration (0x6085)
/// to rest and stays in "operation enabled", following new setpoints again when they come.
inline constexpr std::uint16_t kSetpointLossExtrapolation = 0x2070;
inline constexpr std::int8_t kModeCsp = 8;  ///< cyclic synchronous position
/// 0x605A: slow down on the quick-stop ramp and stay in "quick stop active".
inline constexpr std::int16_t kQuickStopRampStay = 6;
/// 0x605E: slow down on the quick-stop ramp (then fault).
inline constexpr std::int16_t kFaultReactionQuickStopRamp = 2;
/// Statusword bit 12 in CSP: the drive follows the command value (0: it runs its own reaction,
/// e.g. a missing setpoint extrapolated or braked).
inline constexpr std::uint16_t kSwFollowsCommand = 0x1000;

// Controlwords (CiA 402 device control commands).
inline constexpr std::uint16_t kCwShutdown = 0x0006;
inline constexpr std::uint16_t kCwSwitchOn = 0x0007;
inline constexpr std::uint16_t kCwEnableOperation = 0x000F;
inline constexpr std::uint16_t kCwQuickStop = 0x0002;
inline constexpr std::uint16_t kCwDisableVoltage = 0x0000;
inline constexpr std::uint16_t kCwFaultReset = 0x0080;

enum class DriveState : std::uint8_t {
  kNotReadyToSwitchOn,
  kSwitchOnDisabled,
  kReadyToSwitchOn,
  kSwitchedOn,
  kOperationEnabled,
  kQuickStopActive,
  kFaultReactionActive,
  kFault,
};

/// The state a statusword reports (CiA 402 table of statusword bits 0-3, 5, 6).
DriveState drive_state(std::uint16_t statusword) noexcept;
/// The statusword bits of @p s (what a drive reports in that state).
std::uint16_t statusword_of(DriveState s) noexcept;
const char* to_string(DriveState s) noexcept;

/// SDO abort codes (CiA 301) by name; "unknown abort code" otherwise.
const char* sdo_abort_name(std::uint32_t code) noexcept;
/// EMCY error codes (CiA 301 / 402) by name, by the most specific known prefix.
const char* emcy_name(std::uint16_t code) noexcept;

// Frames.
CanFrame nmt_frame(NmtCommand command, std::uint8_t node) noexcept;  ///< node 0: all nodes
CanFrame sync_frame() noexcept;
CanFrame heartbeat_frame(std::uint8_t node, NmtState state) noexcept;
CanFrame emcy_frame(std::uint8_t node, std::uint16_t code, std::uint8_t error_register) noexcept;
/// Expedited download request of @p size (1, 2 or 4) bytes.
CanFrame sdo_download(std::uint8_t node, std::uint16_t index, std::uint8_t sub, std::uint32_t value,
                      std::uint8_t size) noexcept;
CanFrame sdo_upload(std::uint8_t node, std::uint16_t index, std::uint8_t sub) noexcept;

/// A decoded SDO reply.
struct SdoReply {
  enum class Kind : std::uint8_t { kDownloadOk, kUploadOk, kAbort, kMalformed };
  Kind kind = Kind::kMalformed;
  std::uint16_t index = 0;
  std::uint8_t sub = 0;
  std::uint32_t value = 0;  ///< upload data, or the abort code
  std::uint8_t size = 0;
};
SdoReply decode_sdo_reply(const CanFrame& f) noexcept;

/// Little-endian field helpers.
inline std::uint16_t get_u16(const CanFrame& f, std::size_t at) noexcept {
  return static_cast<std::uint16_t>(f.data[at] | (f.data[at + 1] << 8));
}
inline std::uint32_t get_u32(const CanFrame& f, std::size_t at) noexcept {
  return static_cast<std::uint32_t>(f.data[at]) |
         (static_cast<std::uint32_t>(f.data[at + 1]) << 8) |
         (static_cast<std::uint32_t>(f.data[at + 2]) << 16) |
         (static_cast<std::uint32_t>(f.data[at + 3]) << 24);
}
inline void put_u16(CanFrame& f, std::size_t at, std::uint16_t v) noexcept {
  f.data[at] = static_cast<std::uint8_t>(v & 0xFF);
  f.data[at + 1] = static_cast<std::uint8_t>(v >> 8);
}
inline void put_u32(CanFrame& f, std::size_t at, std::uint32_t v) noexcept {
  for (std::size_t i = 0; i < 4; ++i) {
    f.data[at + i] = static_cast<std::uint8_t>((v >> (8 * i)) & 0xFF);
  }
}

}  // namespace linetrack::drivers::canopen
