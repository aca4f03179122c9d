#include "linetrack/drivers/canopen/canopen.hpp"

namespace linetrack::drivers::canopen {

DriveState drive_state(std::uint16_t sw) noexcept {
  // Bits 0 ready to switch on, 1 switched on, 2 operation enabled, 3 fault, 5 quick stop (low
  // active), 6 switch on disabled.
  if ((sw & 0x004F) == 0x0000) {
    return DriveState::kNotReadyToSwitchOn;
  }
  if ((sw & 0x004F) == 0x0040) {
    return DriveState::kSwitchOnDisabled;
  }
  if ((sw & 0x006F) == 0x0021) {
    return DriveState::kReadyToSwitchOn;
  }
  if ((sw & 0x006F) == 0x0023) {
    return DriveState::kSwitchedOn;
  }
  if ((sw & 0x006F) == 0x0027) {
    return DriveState::kOperationEnabled;
  }
  if ((sw & 0x006F) == 0x0007) {
    return DriveState::kQuickStopActive;
  }
  if ((sw & 0x004F) == 0x000F) {
    return DriveState::kFaultReactionActive;
  }
  return DriveState::kFault;
}

std::uint16_t statusword_of(DriveState s) noexcept {
  switch (s) {
    case DriveState::kNotReadyToSwitchOn:
      return 0x0000;
    case DriveState::kSwitchOnDisabled:
      return 0x0040;
    case DriveState::kReadyToSwitchOn:
      return 0x0021;
    case DriveState::kSwitchedOn:
      return 0x0023;
    case DriveState::kOperationEnabled:
      return 0x0027;
    case DriveState::kQuickStopActive:
      return 0x0007;
    case DriveState::kFaultReactionActive:
      return 0x000F;
    case DriveState::kFault:
      return 0x0008;
  }
  return 0x0008;
}

const char* to_string(DriveState s) noexcept {
  switch (s) {
    case DriveState::kNotReadyToSwitchOn:
      return "not ready to switch on";
    case DriveState::kSwitchOnDisabled:
      return "switch on disabled";
    case DriveState::kReadyToSwitchOn:
      return "ready to switch on";
    case DriveState::kSwitchedOn:
      return "switched on";
    case DriveState::kOperationEnabled:
      return "operation enabled";
    case DriveState::kQuickStopActive:
      return "quick stop active";
    case DriveState::kFaultReactionActive:
      return "fault reaction active";
    case DriveState::kFault:
      return "fault";
  }
  return "?";
}

const char* sdo_abort_name(std::uint32_t code) noexcept {
  switch (code) {
    case 0x05030000:
      return "toggle bit not alternated";
    case 0x05040000:
      return "SDO protocol timed out";
    case 0x05040001:
      return "client/server command specifier not valid or unknown";
    case 0x05040005:
      return "out of memory";
    case 0x06010000:
      return "unsupported access to an object";
    case 0x06010001:
      return "attempt to read a write only object";
    case 0x06010002:
      return "attempt to write a read only object";
    case 0x06020000:
      return "object does not exist in the object dictionary";
    case 0x06040041:
      return "object cannot be mapped to the PDO";
    case 0x06040042:
      return "the number and length of the objects to be mapped would exceed PDO length";
    case 0x06040043:
      return "general parameter incompatibility reason";
    case 0x06060000:
      return "access failed due to a hardware error";
    case 0x06070010:
      return "data type does not match, length of service parameter does not match";
    case 0x06090011:
      return "sub-index does not exist";
    case 0x06090030:
      return "invalid value for parameter";
    case 0x06090031:
      return "value of parameter written too high";
    case 0x06090032:
      return "value of parameter written too low";
    case 0x08000000:
      return "general error";
    case 0x08000020:
      return "data cannot be transferred or stored to the application";
    case 0x08000021:
      return "data cannot be transferred because of local control";
    case 0x08000022:
      return "data cannot be transferred because of the present device state";
    default:
      return "unknown abort code";
  }
}

const char* emcy_name(std::uint16_t code) noexcept {
  switch (code) {
    case 0x0000:
      return "error reset or no error";
    case 0x2310:
      return "continuous over-current";
    case 0x3210:
      return "DC link over-voltage";
    case 0x3220:
      return "DC link under-voltage";
    case 0x4210:
      return "excess temperature device";
    case 0x5441:
      return "safe torque off active";
    case 0x7121:
      return "motor blocked";
    case 0x7305:
      return "incremental sensor 1 fault";
    case 0x8130:
      return "life guard error or heartbeat error";
    case 0x8611:
      return "following error";
    case 0x8612:
      return "reference limit";
    default:
      break;
  }
  switch (code >> 12) {
    case 0x1:
      return "generic error";
    case 0x2:
      return "current";
    case 0x3:
      return "voltage";
    case 0x4:
      return "temperature";
    case 0x5:
      return "device hardware";
    case 0x6:
      return "device software";
    case 0x7:
      return "additional modules";
    case 0x8:
      return "monitoring";
    case 0x9:
      return "external error";
    case 0xF:
      return (code >> 8) == 0xFF ? "device specific" : "additional functions";
    default:
      return "unknown error code";
  }
}

CanFrame nmt_frame(NmtCommand command, std::uint8_t node) noexcept {
  CanFrame f;
  f.id = kNmt;
  f.dlc = 2;
  f.data[0] = static_cast<std::uint8_t>(command);
  f.data[1] = node;
  return f;
}

CanFrame sync_frame() noexcept {
  CanFrame f;
  f.id = kSync;
  f.dlc = 0;
  return f;
}

CanFrame heartbeat_frame(std::uint8_t node, NmtState state) noexcept {
  CanFrame f;
  f.id = kHeartbeatBase + node;
  f.dlc = 1;
  f.data[0] = static_cast<std::uint8_t>(state);
  return f;
}

CanFrame emcy_frame(std::uint8_t node, std::uint16_t code, std::uint8_t error_register) noexcept {
  CanFrame f;
  f.id = kEmcyBase + node;
  f.dlc = 8;
  put_u16(f, 0, code);
  f.data[2] = error_register;
  return f;
}

CanFrame sdo_download(std::uint8_t node, std::uint16_t index, std::uint8_t sub, std::uint32_t value,
                      std::uint8_t size) noexcept {
  CanFrame f;
  f.id = kSdoRxBase + node;
  f.dlc = 8;
  // Expedited, size indicated: 0x23 (4 bytes), 0x27 (3), 0x2B (2), 0x2F (1).
  f.data[0] = static_cast<std::uint8_t>(0x23 | ((4 - size) << 2));
  put_u16(f, 1, index);
  f.data[3] = sub;
  put_u32(f, 4, value);
  return f;
}

CanFrame sdo_upload(std::uint8_t node, std::uint16_t index, std::uint8_t sub) noexcept {
  CanFrame f;
  f.id = kSdoRxBase + node;
  f.dlc = 8;
  f.data[0] = 0x40;
  put_u16(f, 1, index);
  f.data[3] = sub;
  return f;
}

SdoReply decode_sdo_reply(const CanFrame& f) noexcept {
  SdoReply r;
  if (f.dlc != 8) {
    return r;
  }
  r.index = get_u16(f, 1);
  r.sub = f.data[3];
  const std::uint8_t cs = f.data[0];
  if (cs == 0x60) {
    r.kind = SdoReply::Kind::kDownloadOk;
  } else if (cs == 0x80) {
    r.kind = SdoReply::Kind::kAbort;
    r.value = get_u32(f, 4);
  } else if ((cs & 0xE3) == 0x43) {
    r.kind = SdoReply::Kind::kUploadOk;
    r.size = static_cast<std::uint8_t>(4 - ((cs >> 2) & 0x3));
    r.value = get_u32(f, 4);
    if (r.size < 4) {
      r.value &= (1U << (8 * r.size)) - 1;
    }
  } else if (cs == 0x42) {
    r.kind = SdoReply::Kind::kUploadOk;  // expedited, size not indicated
    r.size = 4;
    r.value = get_u32(f, 4);
  }
  return r;
}

}  // namespace linetrack::drivers::canopen
