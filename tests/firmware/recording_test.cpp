// Recording and bit-exact replay, end to end through the linetrack executable: the replay
// check, what-if replays, damaged files (exit code 2, named offsets), kill -9 while recording,
// the independent reader (Foxglove's @mcap/core under node) and the committed recording.
#include "linetrack/firmware/recording.hpp"

#include <fcntl.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <thread>

#include "linetrack/drivers/mcap/mcap.hpp"
#include "linetrack/firmware/recording_reader.hpp"

extern char** environ;

namespace linetrack::firmware {
namespace {

namespace fs = std::filesystem;
using ::testing::ContainsRegex;
using ::testing::HasSubstr;

const std::string kBin = LINETRACK_BINARY;
const std::string kSrc = LINETRACK_SOURCE_DIR;
const std::string kErrors =
    " --set sim.truth.time_offset_s=0.01 --set sim.truth.optical_axis_rotation_rad=0.015"
    " --set sim.truth.scale_error=0.003";

struct Result {
  int status = -1;
  std::string out;
  std::string err;
};

std::string slurp(const std::string& f) {
  std::ifstream in(f, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::string temp(const std::string& name) {
  return (fs::temp_directory_path() / ("linetrack_rec_" + std::to_string(::getpid()) + "_" + name))
      .string();
}

Result sh(const std::string& cmd) {
  const std::string out = temp("out.txt");
  const std::string err = temp("err.txt");
  Result r;
  const int s = std::system((cmd + " >" + out + " 2>" + err).c_str());
  r.status = WIFEXITED(s) ? WEXITSTATUS(s) : -1;
  r.out = slurp(out);
  r.err = slurp(err);
  return r;
}

// One recording of the paper run with the paper's errors and the adaptation thread, shared by
// the tests that only read it.
const std::string& paper_recording() {
  static const std::string f = [] {
    const std::string file = temp("paper.mcap");
    const Result r = sh(kBin + " run -c " + kSrc + "/config/sim-paper.yaml" + kErrors +
                        " --adapt --record " + file);
    EXPECT_EQ(r.status, 0) << r.err;
    return file;
  }();
  return f;
}

void rewrite(const std::string& in, const std::string& out,
             const std::function<void(drivers::mcap::Reader&, drivers::mcap::Writer&)>& body) {
  drivers::mcap::Reader r(in);
  drivers::mcap::Writer w(out, {});
  body(r, w);
  w.close();
}

TEST(RecordReplay, ReplayOfARecordedRunIsBitIdentical) {
  const Result r = sh(kBin + " replay " + paper_recording() + " --check --json");
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["check"]["identical"].get<bool>());
  EXPECT_EQ(j["check"]["differing_cycles"].get<int>(), 0);
  EXPECT_GT(j["cycles"].get<int>(), 140);
  EXPECT_GT(j["frames"].get<int>(), 140);
  EXPECT_EQ(j["rows_missing"].get<int>(), 0);
  EXPECT_EQ(j["recorded_cycles_dropped"].get<int>(), 0);
  RecordProperty("replay_realtime_factor", std::to_string(j["realtime_factor"].get<double>()));
}

TEST(RecordReplay, FullFramesOnTheFastCellReplayBitIdentical) {
  const std::string file = temp("fast_full.mcap");
  const Result rec = sh(kBin + " run -c " + kSrc + "/config/sim-fast.yaml" + kErrors +
                        " --duration 0.6 --record-frames full --record " + file);
  ASSERT_EQ(rec.status, 0) << rec.err;
  const Result r = sh(kBin + " replay " + file + " --check --json");
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_TRUE(nlohmann::json::parse(r.out)["check"]["identical"].get<bool>());
  // Whole frames: a what-if that reads other rows still finds every pixel.
  const Result w = sh(kBin + " replay " + file + " --json --set vision.lookahead_steps=20");
  ASSERT_EQ(w.status, 0) << w.err;
  EXPECT_EQ(nlohmann::json::parse(w.out)["rows_missing"].get<int>(), 0);
  fs::remove(file);
}

TEST(RecordReplay, TheCheckFindsAChangedControllerAndWhatIfReportsIt) {
  const Result r = sh(kBin + " replay " + paper_recording() +
                      " --check --json --set vision.search_halfwidth_px=20");
  EXPECT_EQ(r.status, 1) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_FALSE(j["check"]["identical"].get<bool>());
  EXPECT_GT(j["check"]["first_difference"]["tick"].get<int>(), 0);
  EXPECT_FALSE(j["check"]["first_difference"]["field"].get<std::string>().empty());
  const Result w =
      sh(kBin + " replay " + paper_recording() + " --json --set control.feedforward=false");
  ASSERT_EQ(w.status, 0) << w.err;
  EXPECT_GT(nlohmann::json::parse(w.out)["max_command_change_rad"].get<double>(), 1e-4);
  const Result bad = sh(kBin + " replay " + paper_recording() + " --set vision.nope=1");
  EXPECT_EQ(bad.status, 2);
  EXPECT_THAT(bad.err, HasSubstr("vision.nope"));
}

TEST(RecordReplay, DamagedOrForeignFilesGiveExitCode2WithTheOffset) {
  const std::string good = slurp(paper_recording());
  auto write = [](const std::string& f, const std::string& bytes) {
    std::ofstream(f, std::ios::binary) << bytes;
  };
  const std::string f = temp("damaged.mcap");
  // Truncated in the middle.
  write(f, good.substr(0, good.size() / 2));
  Result r = sh(kBin + " replay " + f);
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, ContainsRegex("offset [0-9]+"));
  EXPECT_THAT(r.err, ContainsRegex("truncated|cut off"));
  // A flipped byte in a chunk.
  std::string flipped = good;
  flipped[good.size() / 3] = static_cast<char>(flipped[good.size() / 3] ^ 0x10);
  write(f, flipped);
  r = sh(kBin + " replay " + f);
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_THAT(r.err, ContainsRegex("offset [0-9]+"));
  // Not MCAP at all.
  write(f, "hello");
  r = sh(kBin + " replay " + f);
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("not an MCAP file"));
  // Another format version, an unknown schema, a missing channel: well-formed MCAP files.
  auto copy_with = [&](const std::string& version, const std::string& drop_topic,
                       const std::string& rename_schema) {
    rewrite(paper_recording(), f, [&](drivers::mcap::Reader& in, drivers::mcap::Writer& out) {
      std::vector<std::pair<std::vector<std::uint8_t>, drivers::mcap::MessageView>> msgs;
      (void)in.read([&](const drivers::mcap::MessageView& m) {
        msgs.emplace_back(std::vector<std::uint8_t>(m.data.begin(), m.data.end()), m);
      });
      std::map<std::uint16_t, std::uint16_t> sid;
      for (const auto& [id, s] : in.schemas()) {
        sid[id] =
            out.add_schema(s.name == rename_schema ? s.name + "V2" : s.name, s.encoding, s.data);
      }
      std::map<std::uint16_t, std::uint16_t> cid;
      for (const auto& [id, c] : in.channels()) {
        if (c.topic != drop_topic) {
          cid[id] = out.add_channel(c.topic, sid[c.schema_id], c.message_encoding);
        }
      }
      for (auto m : in.metadata()) {
        m.metadata["format_version"] = version;
        out.write_metadata(m);
      }
      for (const auto& a : in.attachments()) {
        out.write_attachment(a);
      }
      for (const auto& [d, m] : msgs) {
        if (cid.count(m.channel_id) != 0) {
          out.write_message(cid[m.channel_id], m.sequence, m.log_time, m.publish_time, d);
        }
      }
    });
  };
  copy_with(kRecordingFormatVersion, "", "");
  EXPECT_EQ(sh(kBin + " replay " + f + " --check").status, 0);  // the copy itself is fine
  copy_with("99", "", "");
  r = sh(kBin + " replay " + f);
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("format version 99"));
  copy_with(kRecordingFormatVersion, "/robot/joints", "");
  r = sh(kBin + " replay " + f);
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("/robot/joints missing"));
  copy_with(kRecordingFormatVersion, "", "linetrack_msgs/msg/CycleRecord");
  r = sh(kBin + " replay " + f);
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("unknown schema"));
  fs::remove(f);
}

// kill -9 while recording on the wall clock: the file is cut off in the middle of a chunk;
// replay says so (exit 2), record-fix recovers every complete chunk, and the recovered part
// replays bit-identically.
TEST(RecordReplay, KillDashNineLosesAtMostTheChunkBeingWritten) {
  const std::string f = temp("killed.mcap");
  fs::remove(f);
  const std::string cfg = kSrc + "/config/sim-paper.yaml";
  std::vector<std::string> args = {kBin,         "run", "-c",       cfg, "--realtime",
                                   "--duration", "60",  "--record", f,   "--record-frames",
                                   "full"};
  std::vector<char*> argv;
  for (std::string& a : args) {
    argv.push_back(a.data());
  }
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", O_WRONLY, 0);
  pid_t pid = 0;
  ASSERT_EQ(posix_spawn(&pid, kBin.c_str(), &actions, nullptr, argv.data(), environ), 0);
  posix_spawn_file_actions_destroy(&actions);
  // Full frames are ~0.4 MB each: wait until several chunks are on disk.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (std::chrono::steady_clock::now() < deadline &&
         (!fs::exists(f) || fs::file_size(f) < 6U * 1024 * 1024)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_EQ(::kill(pid, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFSIGNALED(status));
  ASSERT_GE(fs::file_size(f), 6U * 1024 * 1024) << "the recorder wrote too little in 60 s";

  Result r = sh(kBin + " replay " + f);
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, ContainsRegex("truncated|cut off"));
  const std::string fixed = temp("killed.fixed.mcap");
  r = sh(kBin + " record-fix " + f + " --out " + fixed);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("recovered"));
  r = sh(kBin + " replay " + fixed + " --check --json");
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["check"]["identical"].get<bool>());
  // A chunk holds at most ~2 full frames: nearly everything before the kill came back.
  const double frames_on_disk = static_cast<double>(fs::file_size(f)) / (768.0 * 576.0);
  EXPECT_GT(j["cycles"].get<double>(), 0.5 * frames_on_disk);
  RecordProperty("recovered_cycles", std::to_string(j["cycles"].get<int>()));
  fs::remove(f);
  fs::remove(fixed);
}

// Foxglove's reader (not ours) reads the container, checks the CRCs, follows the indexes and
// decodes every message with the embedded ros2msg schema; its counts equal ours.
TEST(RecordReplay, AnIndependentReaderReadsOurFiles) {
  const std::string dir = kSrc + "/tests/firmware/mcap_node";
  ASSERT_TRUE(fs::exists(dir + "/node_modules/@mcap/core"))
      << "run scripts/setup.sh (npm ci in tests/firmware/mcap_node)";
  const Result r = sh("node " + dir + "/check.mjs " + paper_recording());
  ASSERT_EQ(r.status, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  drivers::mcap::Reader ours(paper_recording());
  std::map<std::string, int> counts;
  const auto report = ours.read([&](const drivers::mcap::MessageView& m) {
    ++counts[ours.channels().at(m.channel_id).topic];
  });
  EXPECT_EQ(j["messages"].get<std::uint64_t>(), report.messages);
  EXPECT_EQ(j["statistics_messages"].get<std::uint64_t>(), report.messages);
  EXPECT_EQ(j["chunks"].get<std::uint64_t>(), report.chunks);
  for (const auto& [t, n] : counts) {
    EXPECT_EQ(j["topics"][t].get<int>(), n) << t;
    EXPECT_EQ(j["statistics_topics"][t].get<int>(), n) << t;
  }
  EXPECT_EQ(j["schemas"]["/camera/image"], "sensor_msgs/msg/Image");
  const Recording rec = load_recording(paper_recording());
  ASSERT_FALSE(rec.cycles.empty());
  // Frames "rows": the image is the rows read, stacked (as many as the frame's take lists).
  const auto first = std::find_if(rec.cycles.begin(), rec.cycles.end(),
                                  [](const Recording::Cycle& c) { return c.image; });
  ASSERT_NE(first, rec.cycles.end());
  const int rows = first->rec.io.frame.rows_read;
  EXPECT_GT(rows, 0);
  EXPECT_EQ(j["first_image"]["width"].get<int>(), 768);
  EXPECT_EQ(j["first_image"]["height"].get<int>(), rows);
  EXPECT_EQ(j["first_image"]["encoding"], "mono8");
  EXPECT_EQ(j["first_image"]["bytes"].get<int>(), 768 * rows);
  EXPECT_EQ(j["attachments"].size(), 2U);
  EXPECT_EQ(j["metadata"]["linetrack"]["format_version"], kRecordingFormatVersion);
  const auto& p = j["first_joints"]["position"];
  for (std::size_t k = 0; k < 6; ++k) {
    EXPECT_EQ(p[k].get<double>(), rec.cycles.front().rec.io.joints.position[k]);
  }
}

TEST(RecordReplay, TheCommittedRecordingReplaysBitExact) {
  const std::string f = kSrc + "/tests/data/sim-paper.mcap";
  ASSERT_TRUE(fs::exists(f)) << "regenerate with scripts/make-test-recording.sh";
  EXPECT_LE(fs::file_size(f), 5U * 1024 * 1024);
  const Result r = sh(kBin + " replay " + f + " --check --json");
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["check"]["identical"].get<bool>());
  EXPECT_GT(j["cycles"].get<int>(), 140);
}

}  // namespace
}  // namespace linetrack::firmware
