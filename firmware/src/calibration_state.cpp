#include "linetrack/firmware/calibration_state.hpp"

#include <fcntl.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <map>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "linetrack/firmware/config_reader.hpp"

namespace linetrack::firmware {

namespace {

constexpr const char* kStateFormat = "linetrack-calibration-state/1";

std::string errno_text(const std::string& what, const std::filesystem::path& file) {
  return file.string() + ": " + what + ": " + std::strerror(errno);
}

/// FNV-1a over the values' exact decimal text.
class Fingerprint {
 public:
  void add(double v) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%.17g;", v);
    for (const char* p = buf; *p != '\0'; ++p) {
      hash_ = (hash_ ^ static_cast<unsigned char>(*p)) * 1099511628211ULL;
    }
  }
  [[nodiscard]] std::string hex() const {
    char buf[17];
    std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(hash_));
    return buf;
  }

 private:
  std::uint64_t hash_ = 14695981039346656037ULL;
};

void write_parameter(std::ostream& os, const char* key, const StoredParameter& p) {
  if (!p.present) {
    return;
  }
  os << key << ":\n"
     << "  value: " << p.value << "\n"
     << "  se: " << p.se << "\n"
     << "  written_utc: \"" << p.written_utc << "\"\n"
     << "  source: \"" << p.source << "\"\n";
}

void read_parameter(ConfigReader& r, const YAML::Node& root, const std::string& key,
                    StoredParameter& p) {
  // Each parameter is there only once a command learned it; the recording pass reads all.
  p.present = root[key].IsDefined() || !r.strict();
  if (!p.present) {
    return;
  }
  p.value = r.number(key + ".value", {-0.5, 0.5});
  p.se = r.number(key + ".se", {0.0, 1.0});
  p.written_utc = r.string(key + ".written_utc");
  p.source = r.string(key + ".source");
}

/// Makes a rename or removal of @p file durable: fsync of its directory.
void fsync_directory(const std::filesystem::path& file) {
  const int dir = ::open(file.parent_path().empty() ? "." : file.parent_path().c_str(),
                         O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir >= 0) {
    (void)::fsync(dir);
    ::close(dir);
  }
}

}  // namespace

control::CalibrationParams StoredCalibration::params() const {
  control::CalibrationParams p;
  p.time_offset_s = time_offset_s.present ? time_offset_s.value : 0.0;
  p.scale_error = scale_error.present ? scale_error.value : 0.0;
  p.optical_axis_rotation_rad =
      optical_axis_rotation_rad.present ? optical_axis_rotation_rad.value : 0.0;
  p.version = 1;
  return p;
}

std::string cell_name(const AppConfig& config) {
  return std::filesystem::path(config.file).stem().string();
}

std::string nominal_fingerprint(const AppConfig& config) {
  Fingerprint f;
  const rt::CycleSetup& c = config.cycle;
  f.add(static_cast<double>(c.period.count()));
  for (const auto* v : {&c.dh.a, &c.dh.d, &c.dh.alpha, &c.dh.theta_offset}) {
    for (double x : *v) {
      f.add(x);
    }
  }
  for (const auto* pose : {&c.mount.flange_to_camera, &c.mount.flange_to_tcp}) {
    const auto m = pose->matrix();
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 4; ++j) {
        f.add(m(i, j));
      }
    }
  }
  const vision::Intrinsics& in = c.intrinsics;
  for (double x : {static_cast<double>(in.width_px), static_cast<double>(in.height_px), in.fx_px,
                   in.fy_px, in.cx_px, in.cy_px}) {
    f.add(x);
  }
  if (!in.distortion.none()) {
    // Only a lens with distortion adds it: the fingerprints of states kept before it stay.
    for (double x : {in.distortion.k1, in.distortion.k2, in.distortion.p1, in.distortion.p2}) {
      f.add(x);
    }
  }
  return f.hex();
}

std::filesystem::path calibration_state_path(const AppConfig& config) {
  if (config.state.dir.empty()) {
    throw ConfigError(config.file + ": state.dir: not set (the directory the cell's state is " +
                      "kept in, e.g. /var/lib/linetrack)");
  }
  return std::filesystem::path(config.state.dir) / (cell_name(config) + ".calibration.yaml");
}

std::optional<StoredCalibration> read_stored_calibration(const AppConfig& config) {
  const std::filesystem::path path = calibration_state_path(config);
  if (!std::filesystem::exists(path)) {
    return std::nullopt;
  }
  std::map<std::string, std::string> none;
  const YAML::Node root = load_yaml_with_overrides(path.string(), {}, none);
  StoredCalibration s;
  auto read = [&](ConfigReader& r) {
    const std::string format = r.string("format");
    if (r.strict() && format != kStateFormat) {
      r.out_of_range("format", "'" + format + "', expected '" + kStateFormat + "'");
    }
    s.cell = r.string("cell");
    s.fingerprint = r.string("fingerprint");
    read_parameter(r, root, "time_offset_s", s.time_offset_s);
    read_parameter(r, root, "scale_error", s.scale_error);
    read_parameter(r, root, "optical_axis_rotation_rad", s.optical_axis_rotation_rad);
  };
  ConfigReader recorder(path.string(), root, none, false);
  read(recorder);
  recorder.check_unknown_keys();
  ConfigReader reader(path.string(), root, none, true);
  read(reader);
  // The guard rails: a set is relative to the nominal calibration it was learned with.
  if (s.cell != cell_name(config)) {
    throw ConfigError(path.string() + ": cell: learned for cell '" + s.cell + "', not for '" +
                      cell_name(config) + "' (" + config.file + "): refused");
  }
  const std::string here = nominal_fingerprint(config);
  if (s.fingerprint != here) {
    throw ConfigError(path.string() + ": fingerprint: learned with another arm or camera (" +
                      s.fingerprint + "; " + config.file + " gives " + here +
                      ": robot.dh, robot.tool, robot.camera_mount, the camera intrinsics or "
                      "loop.period_s differ): refused; `linetrack calibration reset -c " +
                      config.file + "` discards it");
  }
  return s;
}

StoredCalibration stored_or_new(const AppConfig& config) {
  if (std::optional<StoredCalibration> s = read_stored_calibration(config)) {
    return *s;
  }
  StoredCalibration s;
  s.cell = cell_name(config);
  s.fingerprint = nominal_fingerprint(config);
  return s;
}

void write_stored_calibration(const AppConfig& config, const StoredCalibration& stored) {
  const std::filesystem::path path = calibration_state_path(config);
  std::ostringstream os;
  os.precision(17);
  os << "# The calibration linetrack learned for cell " << stored.cell
     << " (`linetrack calibration show|reset`). Written atomically; do not edit.\n"
     << "format: \"" << kStateFormat << "\"\n"
     << "cell: \"" << stored.cell << "\"\n"
     << "fingerprint: \"" << stored.fingerprint << "\"\n";
  write_parameter(os, "time_offset_s", stored.time_offset_s);
  write_parameter(os, "scale_error", stored.scale_error);
  write_parameter(os, "optical_axis_rotation_rad", stored.optical_axis_rotation_rad);
  std::filesystem::create_directories(path.parent_path());
  write_file_atomically(path, os.str());
}

bool reset_stored_calibration(const AppConfig& config) {
  const std::filesystem::path path = calibration_state_path(config);
  const bool had = std::filesystem::remove(path);
  if (had) {
    fsync_directory(path);
  }
  return had;
}

void write_file_atomically(const std::filesystem::path& file, const std::string& text) {
  // Built by appending: GCC 12 warns falsely (-Wrestrict) on the chained operator+.
  std::string name = ".";
  name.append(file.filename().string()).append(".tmp.").append(std::to_string(::getpid()));
  const std::filesystem::path tmp = file.parent_path() / name;
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0640);
  if (fd < 0) {
    throw std::runtime_error(errno_text("cannot write", tmp));
  }
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) {
      continue;
    }
    if (n <= 0) {
      const std::string e = errno_text("write", tmp);
      ::close(fd);
      ::unlink(tmp.c_str());
      throw std::runtime_error(e);
    }
    done += static_cast<std::size_t>(n);
  }
  if (::fsync(fd) != 0) {
    const std::string e = errno_text("fsync", tmp);
    ::close(fd);
    ::unlink(tmp.c_str());
    throw std::runtime_error(e);
  }
  ::close(fd);
  if (::rename(tmp.c_str(), file.c_str()) != 0) {
    const std::string e = errno_text("rename", file);
    ::unlink(tmp.c_str());
    throw std::runtime_error(e);
  }
  // The rename itself is durable only once the directory is.
  fsync_directory(file);
}

std::string utc_now() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::filesystem::path new_recording_path(const AppConfig& config) {
  if (config.state.dir.empty()) {
    throw ConfigError(config.file + ": state.dir: not set: `--record auto` records into " +
                      "state.dir/recordings");
  }
  const std::filesystem::path dir = std::filesystem::path(config.state.dir) / "recordings";
  std::filesystem::create_directories(dir);
  std::string stamp = utc_now();
  stamp.erase(std::remove(stamp.begin(), stamp.end(), '-'), stamp.end());
  stamp.erase(std::remove(stamp.begin(), stamp.end(), ':'), stamp.end());
  std::filesystem::path p = dir / (cell_name(config) + "-" + stamp + ".mcap");
  for (int i = 2; std::filesystem::exists(p); ++i) {  // two runs within a second
    p = dir / (cell_name(config) + "-" + stamp + "-" + std::to_string(i) + ".mcap");
  }
  return p;
}

std::size_t prune_recordings(const AppConfig& config, const std::filesystem::path& keep) {
  if (config.state.dir.empty()) {
    return 0;
  }
  const std::filesystem::path dir = std::filesystem::path(config.state.dir) / "recordings";
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) {
    return 0;
  }
  struct Entry {
    std::filesystem::path path;
    std::filesystem::file_time_type time;
    std::uintmax_t size;
  };
  std::vector<Entry> files;
  std::uintmax_t total = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    if (!e.is_regular_file(ec) || e.path().extension() != ".mcap") {
      continue;
    }
    const std::uintmax_t size = e.file_size(ec);
    total += size;
    if (!keep.empty() && std::filesystem::equivalent(e.path(), keep, ec)) {
      continue;  // the one being written
    }
    files.push_back({e.path(), e.last_write_time(ec), size});
  }
  std::sort(files.begin(), files.end(), [](const Entry& a, const Entry& b) {
    return a.time != b.time ? a.time < b.time : a.path < b.path;
  });
  std::size_t removed = 0;
  for (const Entry& f : files) {
    if (total <= config.state.recordings_budget_bytes) {
      break;
    }
    if (std::filesystem::remove(f.path, ec)) {
      total -= f.size;
      ++removed;
    }
  }
  return removed;
}

}  // namespace linetrack::firmware
