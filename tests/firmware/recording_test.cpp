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
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <nlohmann/json.hpp>
#include <thread>

#include "linetrack/drivers/mcap/cdr.hpp"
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

// A copy of the committed recording with the messages of one tick changed: @p keep decides per
// (topic, tick) whether a message stays; before the first message of tick @p stats_tick a
// /recorder/stats message saying @p cycles_dropped cycles were dropped is put in, as the
// recorder writes it after a full ring.
void copy_without(const std::string& out_file,
                  const std::function<bool(const std::string&, std::int64_t)>& keep,
                  std::int64_t stats_tick = -1, std::uint64_t cycles_dropped = 0,
                  const std::string& source = "") {
  rewrite(source.empty() ? paper_recording() : source, out_file,
          [&](drivers::mcap::Reader& in, drivers::mcap::Writer& out) {
            std::vector<std::pair<std::vector<std::uint8_t>, drivers::mcap::MessageView>> msgs;
            (void)in.read([&](const drivers::mcap::MessageView& m) {
              msgs.emplace_back(std::vector<std::uint8_t>(m.data.begin(), m.data.end()), m);
            });
            std::map<std::uint16_t, std::uint16_t> sid;
            for (const auto& [id, sc] : in.schemas()) {
              sid[id] = out.add_schema(sc.name, sc.encoding, sc.data);
            }
            std::map<std::uint16_t, std::uint16_t> cid;
            std::map<std::uint16_t, std::string> topic;
            std::uint16_t stats_channel = 0;
            for (const auto& [id, c] : in.channels()) {
              cid[id] = out.add_channel(c.topic, sid[c.schema_id], c.message_encoding);
              topic[id] = c.topic;
              if (c.topic == "/recorder/stats") {
                stats_channel = cid[id];
              }
            }
            for (const auto& m : in.metadata()) {
              out.write_metadata(m);
            }
            for (const auto& a : in.attachments()) {
              out.write_attachment(a);
            }
            std::int64_t tick = 0;
            bool stats_written = false;
            for (const auto& [d, m] : msgs) {
              const std::string& t = topic[m.channel_id];
              if (t != "/camera/image" && t != "/recorder/stats") {
                std::memcpy(&tick, d.data() + 4, sizeof tick);  // after the CDR header
              }
              if (!stats_written && stats_tick >= 0 && tick == stats_tick) {
                drivers::mcap::CdrWriter w;
                w.put<std::int64_t>(stats_tick).put<std::uint64_t>(cycles_dropped);
                w.put<std::uint64_t>(0).put<std::uint64_t>(0);
                out.write_message(stats_channel, 0, m.log_time, m.log_time, w.bytes());
                stats_written = true;
              }
              if (keep(t, tick)) {
                out.write_message(cid[m.channel_id], m.sequence, m.log_time, m.publish_time, d);
              }
            }
          });
}

// The adaptive feedforward on the rigid-body arm, sim-fast's coupled model (its cross weights
// adapt too): its models reach the loop during the run, are recorded at the tick the loop took
// them (/loop/feedforward and /loop/feedforward_cross), and replay takes them there. Without
// them (both removed) the replay differs from the first publication on; without the cross
// weights alone it refuses at that tick (the model would run uncoupled). A slow pass (0.2 m/s, 7
// s): the coupled model's 60 weights a joint need 2.5 s parts of the window. Over the shipped
// line's cover, where most rows are read twice: with 192 noted rows a frame the recording lacked
// rows at this speed and the replay differed from tick 1346 on (drivers/tap.hpp notes 256 now).
TEST(RecordReplay, TheAdaptiveFeedforwardsModelsReplayAtTheirTicks) {
  const std::string file = temp("ff_adapt.mcap");
  const Result rec = sh(kBin + " run -c " + kSrc + "/config/sim-fast.yaml" +
                        " --set cell.reference.speed_mps=0.2 --set adapt.feedforward.enabled=true"
                        " --set adapt.feedforward.window_s=5"
                        " --set adapt.feedforward.holdout_fraction=0.5"
                        " --set adapt.feedforward.update_every_s=2.5 --json --record " +
                        file);
  ASSERT_EQ(rec.status, 0) << rec.err;
  const auto summary = nlohmann::json::parse(rec.out);
  const auto& ff = summary["feedforward_adaptation"];
  ASSERT_GE(ff["published"].get<int>(), 1) << ff.dump();
  EXPECT_EQ(ff["model_version"].get<int>(), ff["published"].get<int>());
  const Result r = sh(kBin + " replay " + file + " --check --json");
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_TRUE(nlohmann::json::parse(r.out)["check"]["identical"].get<bool>());
  EXPECT_EQ(nlohmann::json::parse(r.out)["rows_missing"].get<int>(), 0);
  const std::string stripped = temp("ff_adapt_stripped.mcap");
  copy_without(
      stripped,
      [](const std::string& topic, std::int64_t) {
        return topic != "/loop/feedforward" && topic != "/loop/feedforward_cross";
      },
      -1, 0, file);
  const Result s = sh(kBin + " replay " + stripped + " --check --json");
  EXPECT_EQ(s.status, 1) << s.out << s.err;
  const auto j = nlohmann::json::parse(s.out);
  EXPECT_FALSE(j["check"]["identical"].get<bool>());
  EXPECT_GE(j["check"]["first_difference"]["tick"].get<int>(), 1250);  // the first update
  // The cross weights alone removed: the published model is not the one the file started with
  // (no coupling), and replay says so at its tick instead of running another controller.
  copy_without(
      stripped,
      [](const std::string& topic, std::int64_t) { return topic != "/loop/feedforward_cross"; }, -1,
      0, file);
  const Result c = sh(kBin + " replay " + stripped + " --check --json");
  EXPECT_NE(c.status, 0);
  EXPECT_THAT(c.err,
              ContainsRegex("/loop/feedforward at tick [0-9]+: 8 \\+ 2 \\+ 0 cross taps, the "
                            "recorded feedforward.yaml has 8 \\+ 2 \\+ 8"));
  fs::remove(stripped);
  fs::remove(file);
}

// `identify --from-recording`: the coupled model identified on the multisine, refitted on two
// recorded runs of the task (fixed 0.7 m/s, time scaling at 1.2), tracks the task better; the
// last recording judges the fit of the others. Bad input is refused naming the file: another
// loop period (the committed 20 ms recording), other taps than the model's.
TEST(RecordReplay, IdentifyFromRecordingsRefitsTheModelOnTheTask) {
  const std::string cfg = " -c " + kSrc + "/config/sim-fast.yaml";
  const std::string ms = temp("multisine.yaml");
  const std::string refit = temp("refit.yaml");
  ASSERT_EQ(sh(kBin + " identify" + cfg + " --out " + ms).status, 0);
  const std::string with_ms = " --set control.feedforward_file=" + ms;
  const std::string a = temp("task_a.mcap");
  const std::string b = temp("task_b.mcap");
  ASSERT_EQ(sh(kBin + " run" + cfg + with_ms + " --record " + a).status, 0);
  ASSERT_EQ(sh(kBin + " run" + cfg + with_ms +
               " --set cell.reference.time_scaling=true --set cell.reference.speed_mps=1.2"
               " --record " +
               b)
                .status,
            0);
  const Result r = sh(kBin + " identify" + cfg + with_ms + " --out " + refit +
                      " --from-recording " + a + " --from-recording " + b);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("refitted 8 future + 2 past + 8 cross taps per joint"));
  EXPECT_THAT(r.out, HasSubstr("the last recording, refitted without it"));
  const auto mean_at = [&](const std::string& model) {
    const Result run = sh(kBin + " run" + cfg + " --set control.feedforward_file=" + model +
                          " --set cell.reference.speed_mps=0.8 --json");
    EXPECT_EQ(run.status, 0) << run.err;
    return nlohmann::json::parse(run.out)["mean_path_error_mm"].get<double>();
  };
  const double before = mean_at(ms);
  const double after = mean_at(refit);
  std::printf("mean path error at 0.8 m/s: multisine model %.4f mm, refitted %.4f mm\n", before,
              after);
  EXPECT_LT(after, 0.8 * before);
  const Result period = sh(kBin + " identify" + cfg + with_ms + " --out " + refit +
                           " --from-recording " + kSrc + "/tests/data/sim-paper.mcap");
  EXPECT_EQ(period.status, 2);
  EXPECT_THAT(period.err, HasSubstr("sim-paper.mcap: recorded with a loop period of 0.02"));
  const Result taps = sh(kBin + " identify" + cfg + with_ms +
                         " --set identify.cross_taps=4 --out " + refit + " --from-recording " + a);
  EXPECT_EQ(taps.status, 2);
  EXPECT_THAT(taps.err, HasSubstr(ms + ": the model has 8 future, 2 past and 8 cross taps"));
  for (const auto& f : {ms, refit, a, b}) {
    fs::remove(f);
  }
}

// A wall-clock recording whose recorder fell behind lacks inputs the cycle had. Replay cannot
// reproduce the cycles from there on: it compares those before, names the tick and the
// reason, and exits 4 (not 0: the check is partial; not 1: nothing checked differs).
TEST(RecordReplay, TheCheckEndsWhereTheRecordedInputsEnd) {
  const std::string f = temp("incomplete.mcap");
  constexpr std::int64_t kTick = 100;
  // 1. A frame's pixels not recorded (the frame ring was full): its take says a frame came.
  copy_without(f, [](const std::string& t, std::int64_t k) {
    return !(t == "/camera/image" && k == kTick);
  });
  Result r = sh(kBin + " replay " + f + " --check --json");
  ASSERT_EQ(r.status, 4) << r.out << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["check"]["identical"].get<bool>());
  EXPECT_FALSE(j["check"]["complete"].get<bool>());
  EXPECT_EQ(j["check"]["checked_cycles"].get<std::int64_t>(), kTick);  // ticks 0..99
  EXPECT_EQ(j["check"]["checked_cycles"].get<std::int64_t>() +
                j["check"]["unchecked_cycles"].get<std::int64_t>(),
            j["cycles"].get<std::int64_t>());
  EXPECT_EQ(j["inputs_incomplete"]["from_tick"].get<std::int64_t>(), kTick);
  EXPECT_THAT(j["inputs_incomplete"]["reason"].get<std::string>(), HasSubstr("pixels"));
  EXPECT_EQ(j["frames_without_pixels"].get<int>(), 1);
  EXPECT_GT(j["rows_missing"].get<int>(), 0);  // the cycle's rows are reported missing
  r = sh(kBin + " replay " + f + " --check");
  EXPECT_THAT(r.out, HasSubstr("INCOMPLETE from tick 100"));
  EXPECT_THAT(r.out, HasSubstr("PARTIAL"));

  // 2. A whole cycle dropped (the cycle ring was full): the recorder's stats before the next
  // recorded cycle say so.
  copy_without(
      f, [](const std::string& t, std::int64_t k) { return k != kTick || t == "/recorder/stats"; },
      kTick + 1, 1);
  r = sh(kBin + " replay " + f + " --check --json");
  ASSERT_EQ(r.status, 4) << r.out << r.err;
  j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["check"]["identical"].get<bool>());
  EXPECT_EQ(j["check"]["checked_cycles"].get<std::int64_t>(), kTick);
  EXPECT_EQ(j["inputs_incomplete"]["from_tick"].get<std::int64_t>(), kTick + 1);
  EXPECT_THAT(j["inputs_incomplete"]["reason"].get<std::string>(), HasSubstr("dropped"));

  // 3. The same copy without the stats: the cycles after the gap are compared, and differ (a
  // cycle is missing from the cycle's history); so the marker, not luck, makes case 2 pass.
  copy_without(f, [](const std::string& /*t*/, std::int64_t k) { return k != kTick; });
  r = sh(kBin + " replay " + f + " --check --json");
  EXPECT_EQ(r.status, 1) << r.out << r.err;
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
  // On the wall clock the loop never waits for the recorder: on a loaded machine it may fall
  // behind and drop (full frames are 0.4 MB each), and the check then covers the cycles up to
  // the first missing input (exit 4, TheCheckEndsWhereTheRecordedInputsEnd).
  ASSERT_TRUE(r.status == 0 || r.status == 4) << r.out << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["check"]["identical"].get<bool>());
  EXPECT_EQ(j["check"]["complete"].get<bool>(), r.status == 0);
  EXPECT_GT(j["check"]["checked_cycles"].get<int>(), 0);
  if (r.status == 4) {
    EXPECT_TRUE(j.contains("inputs_incomplete")) << r.out;
  }
  // A chunk holds at most ~2 full frames: nearly everything before the kill came back (the
  // frames the recorder dropped were never on disk).
  const double frames_on_disk = static_cast<double>(fs::file_size(f)) / (768.0 * 576.0);
  EXPECT_GT(j["cycles"].get<double>() - j["frames_without_pixels"].get<double>(),
            0.5 * frames_on_disk);
  RecordProperty("unchecked_cycles", std::to_string(j["check"]["unchecked_cycles"].get<int>()));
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
