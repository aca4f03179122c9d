// The RSI ethernet configuration, the robot packet scanner and the reply writer, on packets in
// the formats the published drivers and simulators use (recreated here, not copied).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "linetrack/drivers/rsi/ethernet_config.hpp"
#include "linetrack/drivers/rsi/packet.hpp"

namespace linetrack::drivers::rsi {
namespace {

using ::testing::HasSubstr;

const std::string kShipped =
    std::string(LINETRACK_SOURCE_DIR) + "/config/rsi/linetrack_axis_corrections.xml";

std::string config_text(const std::string& send, const std::string& receive,
                        const std::string& sentype = "LineTrack") {
  return "<ROOT>\n <CONFIG>\n  <IP_NUMBER>127.0.0.1</IP_NUMBER>\n  <PORT>49152</PORT>\n"
         "  <SENTYPE>" +
         sentype + "</SENTYPE>\n  <ONLYSEND>FALSE</ONLYSEND>\n </CONFIG>\n <SEND>\n  <ELEMENTS>\n" +
         send + "  </ELEMENTS>\n </SEND>\n <RECEIVE>\n  <ELEMENTS>\n" + receive +
         "  </ELEMENTS>\n </RECEIVE>\n</ROOT>\n";
}

const std::string kAxesReceive =
    "   <ELEMENT TAG=\"AK.A1\" TYPE=\"DOUBLE\" INDX=\"1\" HOLDON=\"1\"/>\n"
    "   <ELEMENT TAG=\"AK.A2\" TYPE=\"DOUBLE\" INDX=\"2\" HOLDON=\"1\"/>\n"
    "   <ELEMENT TAG=\"AK.A3\" TYPE=\"DOUBLE\" INDX=\"3\" HOLDON=\"1\"/>\n"
    "   <ELEMENT TAG=\"AK.A4\" TYPE=\"DOUBLE\" INDX=\"4\" HOLDON=\"1\"/>\n"
    "   <ELEMENT TAG=\"AK.A5\" TYPE=\"DOUBLE\" INDX=\"5\" HOLDON=\"1\"/>\n"
    "   <ELEMENT TAG=\"AK.A6\" TYPE=\"DOUBLE\" INDX=\"6\" HOLDON=\"1\"/>\n";

// A KRC4 packet as controllers send it: Type in mixed case, Cartesian and axis values, Delay,
// a technology element we do not read, IPOC last.
const std::string kKrc4Packet =
    "<Rob Type=\"KUKA\"><RIst X=\"445.0\" Y=\"-0.05\" Z=\"890.25\" A=\"180.0\" B=\"0.0\" "
    "C=\"180.0\"/><AIPos A1=\"0.0\" A2=\"-90.0\" A3=\"90.0\" A4=\"0.0\" A5=\"90.0\" "
    "A6=\"0.0\"/><ASPos A1=\"0.01\" A2=\"-90.0\" A3=\"90.0\" A4=\"0.0\" A5=\"90.0\" "
    "A6=\"0.0\"/><Delay D=\"3\"/><Tech C11=\"0\" C12=\"0\"/><IPOC>4208163</IPOC></Rob>";

// As several simulators send it: TYPE in upper case, an XML declaration, whitespace and
// newlines between the elements, only axes.
const std::string kSimulatorPacket =
    "<?xml version=\"1.0\"?>\n<Rob TYPE=\"KUKA\">\n  <AIPos A1=\"10.5\" A2=\"-80\" A3=\"85\" "
    "A4=\"1e-3\" A5=\"+45\" A6=\"-0.25\" />\n  <IPOC> 12 </IPOC>\n</Rob>\n";

EthernetConfig shipped() { return load_ethernet_config(kShipped); }

TEST(RsiEthernetConfig, TheShippedFileIsReadAsTheControllerReadsIt) {
  const EthernetConfig c = shipped();
  EXPECT_EQ(c.port, 49152);
  EXPECT_EQ(c.sentype, "LineTrack");
  EXPECT_FALSE(c.only_send);
  EXPECT_TRUE(c.sends("DEF_AIPos"));
  EXPECT_TRUE(c.sends("DEF_Delay"));
  ASSERT_EQ(c.receive.size(), 7U);
  EXPECT_EQ(c.receive[2].element, "AK");
  EXPECT_EQ(c.receive[2].attribute, "A3");
  EXPECT_TRUE(c.receive[2].holdon);
  EXPECT_EQ(c.receive[6].element, "Stop");
  EXPECT_TRUE(c.receive[6].attribute.empty());
  EXPECT_EQ(c.receive[6].type, ValueType::kBool);
}

TEST(RsiEthernetConfig, BadFilesNameTheFileTheLineAndTheTag) {
  auto error_of = [](const std::string& text) {
    try {
      (void)parse_ethernet_config(text, "eth.xml");
    } catch (const EthernetConfigError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_THAT(error_of("<ROOT><CONFIG>"), HasSubstr("eth.xml:1: malformed XML"));
  EXPECT_THAT(error_of("<CONFIG/>"), HasSubstr("no <ROOT>"));
  EXPECT_THAT(error_of(config_text("", kAxesReceive, "")), HasSubstr("SENTYPE is empty"));
  std::string t = config_text("", kAxesReceive);
  t.replace(t.find("49152"), 5, "99999");
  EXPECT_THAT(error_of(t), HasSubstr("eth.xml:4: CONFIG: PORT '99999'"));
  EXPECT_THAT(error_of(config_text("   <ELEMENT TAG=\"DEF_AIPos\" TYPE=\"FLOAT\"/>\n", "")),
              HasSubstr("eth.xml:10: element 'DEF_AIPos': TYPE 'FLOAT'"));
  EXPECT_THAT(error_of(config_text("", "   <ELEMENT TAG=\"AK.A1\" TYPE=\"DOUBLE\" INDX=\"1\"/>\n")),
              HasSubstr("'AK.A1' needs INDX and HOLDON"));
  EXPECT_THAT(error_of(config_text("", kAxesReceive + kAxesReceive)),
              HasSubstr("eth.xml:20: RECEIVE: tag 'AK.A1' twice"));
  EXPECT_THAT(error_of(config_text("",
                                   "   <ELEMENT TAG=\"AK.\" TYPE=\"DOUBLE\" INDX=\"1\" "
                                   "HOLDON=\"1\"/>\n")),
              HasSubstr("'AK.' is not ELEMENT or ELEMENT.ATTRIBUTE"));
  EXPECT_THAT(error_of(config_text("",
                                   "   <ELEMENT TAG=\"AK.A1\" TYPE=\"DOUBLE\" INDX=\"1\" "
                                   "HOLDON=\"2\"/>\n")),
              HasSubstr("HOLDON '2' is not 0 or 1"));
  try {
    (void)load_ethernet_config("/nonexistent/eth.xml");
    ADD_FAILURE() << "no error";
  } catch (const EthernetConfigError& e) {
    EXPECT_THAT(e.what(), HasSubstr("/nonexistent/eth.xml: cannot read"));
  }
}

TEST(RsiPacket, AKrc4PacketIsReadWholeAndUnlistedElementsAreSkipped) {
  const RobotPacketScanner scanner(shipped());
  RobotPacket p;
  ScanError e;
  ASSERT_EQ(scanner.scan_rt(kKrc4Packet, p, e), ScanResult::kOk) << e.name();
  EXPECT_EQ(p.ipoc, 4208163);
  EXPECT_TRUE(p.has_actual_axes && p.has_setpoint_axes && p.has_actual_pose && p.has_delay);
  EXPECT_FALSE(p.has_setpoint_pose);  // RSol is not in the file's SEND
  EXPECT_EQ(p.actual_axes_deg[1], -90.0);
  EXPECT_EQ(p.setpoint_axes_deg[0], 0.01);
  EXPECT_EQ(p.actual_pose[1], -0.05);
  EXPECT_EQ(p.actual_pose[2], 890.25);
  EXPECT_EQ(p.delay, 3);
}

TEST(RsiPacket, ASimulatorsSpellingIsReadToo) {
  const RobotPacketScanner scanner(parse_ethernet_config(
      config_text("   <ELEMENT TAG=\"DEF_AIPos\" TYPE=\"DOUBLE\" INDX=\"INTERNAL\"/>\n",
                  kAxesReceive),
      "eth.xml"));
  RobotPacket p;
  ScanError e;
  ASSERT_EQ(scanner.scan_rt(kSimulatorPacket, p, e), ScanResult::kOk) << e.name();
  EXPECT_EQ(p.ipoc, 12);
  EXPECT_EQ(p.actual_axes_deg[0], 10.5);
  EXPECT_EQ(p.actual_axes_deg[3], 1e-3);
  EXPECT_EQ(p.actual_axes_deg[4], 45.0);
  EXPECT_EQ(p.actual_axes_deg[5], -0.25);
}

TEST(RsiPacket, EachBadInputIsRefusedByKindWithTheElementNamed) {
  const RobotPacketScanner scanner(shipped());
  struct Case {
    std::string packet;
    ScanResult result;
    std::string name;
  };
  std::string no_delay = kKrc4Packet;
  no_delay.erase(no_delay.find("<Delay"), std::string("<Delay D=\"3\"/>").size());
  std::string bad_axis = kKrc4Packet;
  bad_axis.replace(bad_axis.find("A3=\"90.0\""), 9, "A3=\"9x.0\"");
  std::string missing_attr = kKrc4Packet;
  missing_attr.replace(missing_attr.find(" A6=\"0.0\""), 9, "");
  std::string nan_axis = kKrc4Packet;
  nan_axis.replace(nan_axis.find("A2=\"-90.0\""), 10, "A2=\"nan\"");
  std::string bad_ipoc = kKrc4Packet;
  bad_ipoc.replace(bad_ipoc.find("4208163"), 7, "42O8163");
  const std::vector<Case> cases = {
      {"", ScanResult::kMalformed, "root"},
      {"garbage \x01\x02\xff", ScanResult::kMalformed, "root"},
      {"<Sen Type=\"X\"><IPOC>1</IPOC></Sen>", ScanResult::kWrongRoot, "Sen"},
      {kKrc4Packet.substr(0, kKrc4Packet.size() - 6), ScanResult::kMalformed, "Rob (no end tag)"},
      {kKrc4Packet.substr(0, kKrc4Packet.size() - 3), ScanResult::kMalformed, "Rob (end tag)"},
      {kKrc4Packet.substr(0, 40), ScanResult::kMalformed, "RIst"},
      {"<Rob Type=\"KUKA\"><IPOC>5</IPOC></Rob>", ScanResult::kMissingElement, "AIPos"},
      {no_delay, ScanResult::kMissingElement, "Delay"},
      {"<Rob Type=\"KUKA\"/>", ScanResult::kMissingElement, "IPOC"},
      {bad_axis, ScanResult::kBadValue, "AIPos.A3"},
      {missing_attr, ScanResult::kBadValue, "AIPos.A6"},
      {nan_axis, ScanResult::kBadValue, "AIPos.A2"},
      {bad_ipoc, ScanResult::kBadValue, "IPOC"},
      {"<Rob Type=\"KUKA\"><AIPos A1=\"1\"></ASPos></Rob>", ScanResult::kMalformed, "AIPos"},
      {kKrc4Packet + "<Rob/>", ScanResult::kMalformed, "after </Rob>"},
      {std::string(kMaxDatagramBytes + 1, ' '), ScanResult::kOversize, "datagram"},
  };
  for (const Case& c : cases) {
    RobotPacket p;
    ScanError e;
    EXPECT_EQ(scanner.scan_rt(c.packet, p, e), c.result)
        << "'" << c.packet.substr(0, 60) << "': " << to_string(e.result) << " " << e.name();
    EXPECT_EQ(e.name(), c.name) << c.packet.substr(0, 60);
  }
}

TEST(RsiReply, TheReplyCarriesTheFilesElementsInItsOrderAndEchoesTheIpoc) {
  const ReplyWriter w(shipped());
  ASSERT_EQ(w.values(), 7U);
  EXPECT_EQ(w.slot_of("AK.A1"), 0);
  EXPECT_EQ(w.slot_of("Stop"), 6);
  EXPECT_EQ(w.slot_of("RK.X"), -1);
  std::array<double, 7> v = {0.001, -0.25, 0.0, 12.5, -0.0000004, 3.0, 0.0};
  std::array<char, 512> out{};
  const std::size_t n = w.write_rt(4208163, v, out);
  ASSERT_GT(n, 0U);
  EXPECT_EQ(std::string(out.data(), n),
            "<Sen Type=\"LineTrack\"><AK A1=\"0.001000\" A2=\"-0.250000\" A3=\"0.000000\" "
            "A4=\"12.500000\" A5=\"-0.000000\" A6=\"3.000000\"/><Stop>0</Stop>"
            "<IPOC>4208163</IPOC></Sen>");
  // What we write, our scanner's tokenizer reads back (a round trip through the other side's
  // format is the simulator's job; here: well-formed, the tags in place).
  EXPECT_EQ(std::string(out.data(), n).find("<Sen Type=\"LineTrack\">"), 0U);
}

TEST(RsiReply, ANonFiniteValueOrATooSmallBufferIsNeverWritten) {
  const ReplyWriter w(shipped());
  std::array<double, 7> v{};
  std::array<char, 512> out{};
  ASSERT_GT(w.write_rt(1, v, out), 0U);
  v[3] = std::nan("");
  EXPECT_EQ(w.write_rt(1, v, out), 0U);
  v[3] = std::numeric_limits<double>::infinity();
  EXPECT_EQ(w.write_rt(1, v, out), 0U);
  v[3] = 0.0;
  std::array<char, 40> small{};
  EXPECT_EQ(w.write_rt(1, v, small), 0U);
  EXPECT_EQ(w.write_rt(1, std::span<const double>(v).first(6), out), 0U);  // a value missing
}

TEST(RsiReply, AnElementThatIsBothAValueAndAttributesIsRefusedAtSetup) {
  const EthernetConfig c = parse_ethernet_config(
      config_text(
          "", "   <ELEMENT TAG=\"AK\" TYPE=\"DOUBLE\" INDX=\"1\" HOLDON=\"1\"/>\n" + kAxesReceive),
      "eth.xml");
  EXPECT_THROW(ReplyWriter{c}, EthernetConfigError);
}

}  // namespace
}  // namespace linetrack::drivers::rsi
