#include "linetrack/drivers/sim/mujoco_arm.hpp"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numbers>
#include <pugixml.hpp>
#include <sstream>
#include <stdexcept>
#include <vector>

namespace linetrack::drivers::sim {

namespace {

struct ModelDeleter {
  void operator()(mjModel* m) const noexcept { mj_deleteModel(m); }
};
struct DataDeleter {
  void operator()(mjData* d) const noexcept { mj_deleteData(d); }
};

struct VfsDeleter {
  void operator()(mjVFS* v) const noexcept {
    mj_deleteVFS(v);
    delete v;  // NOLINT(cppcoreguidelines-owning-memory): the unique_ptr's deleter
  }
};

/// "j3", "e3": built by appending (GCC 12 warns falsely on "j" + std::to_string).
std::string joint_name(char prefix, std::size_t i) {
  std::string name(1, prefix);
  name += std::to_string(i + 1);
  return name;
}

bool elastic(const MujocoArmConfig& c) {
  return std::any_of(c.joint_stiffness.begin(), c.joint_stiffness.end(),
                     [](double k) { return k > 0.0; });
}

/// The model file with a hinge e<i> after each elastic joint j<i> (its axis and position, no
/// limit, the spring and its damping), as MJCF text. Throws naming the file.
std::string with_elastic_joints(const MujocoArmConfig& c, const std::string& where) {
  pugi::xml_document doc;
  const pugi::xml_parse_result parsed = doc.load_file(c.model_file.c_str());
  if (!parsed) {
    throw std::runtime_error(where + ": " + parsed.description());
  }
  for (std::size_t i = 0; i < control::kJoints; ++i) {
    if (!(c.joint_stiffness[i] > 0.0)) {
      continue;
    }
    const std::string name = joint_name('j', i);
    std::string xpath = "//joint[@name='";
    xpath += name;
    xpath += "']";
    const pugi::xpath_node found = doc.select_node(xpath.c_str());
    if (!found) {
      throw std::runtime_error(where + ": no joint '" + name + "' to make elastic");
    }
    pugi::xml_node j = found.node();
    pugi::xml_node e = j.parent().insert_child_after("joint", j);
    e.append_attribute("name") = joint_name('e', i).c_str();
    e.append_attribute("type") = "hinge";
    for (const char* copied : {"axis", "pos"}) {
      if (const pugi::xml_attribute a = j.attribute(copied)) {
        e.append_attribute(copied) = a.value();
      }
    }
    e.append_attribute("limited") = "false";
    e.append_attribute("stiffness") = c.joint_stiffness[i];
    e.append_attribute("damping") = c.joint_spring_damping[i];
    e.append_attribute("frictionloss") = 0.0;
    e.append_attribute("armature") = 0.0;
  }
  std::ostringstream os;
  doc.save(os, "", pugi::format_raw);
  return os.str();
}

}  // namespace

struct MujocoArm::Impl {
  MujocoArmConfig config;
  std::unique_ptr<mjModel, ModelDeleter> model;
  std::unique_ptr<mjData, DataDeleter> data;
  double period_s = 0.0;
  double dt = 0.0;  // physics step = servo tick
  std::size_t steps_per_substep = 1;
  std::size_t ticks_per_cycle = 1;
  std::size_t tick = 0;                     // servo ticks into the current cycle
  std::vector<control::JointVector> queue;  // queue[0] the newest command
  control::JointVector pending = control::JointVector::Zero();
  control::JointVector from = control::JointVector::Zero();  // the cycle's ramp
  control::JointVector to = control::JointVector::Zero();
  control::JointVector integral = control::JointVector::Zero();  // the PIs' integral parts (N m)
  control::JointVector applied = control::JointVector::Zero();
  MujocoArmStats stats;
  // Joint i's motor hinge j<i> and, if elastic, its deflection hinge e<i> (else -1): their
  // qpos and dof addresses.
  std::array<int, control::kJoints> motor_q{};
  std::array<int, control::kJoints> motor_v{};
  std::array<int, control::kJoints> spring_q{};
  std::array<int, control::kJoints> spring_v{};
  std::array<double, control::kJoints> elastic_hz{};  // at the last reset's pose

  void servo_tick() noexcept {
    ++tick;
    const double f =
        std::min(1.0, static_cast<double>(tick) / static_cast<double>(ticks_per_cycle));
    bool saturated = false;
    for (std::size_t j = 0; j < control::kJoints; ++j) {
      const auto i = static_cast<Eigen::Index>(j);
      const JointServoConfig& s = config.joints[j];
      const double setpoint = from[i] + f * (to[i] - from[i]);
      const double setpoint_velocity = (to[i] - from[i]) / period_s;
      const double q = data->qpos[motor_q[j]];
      const double v = data->qvel[motor_v[j]];
      // Position P with the vendor's velocity feedforward, then velocity PI.
      const double demand =
          s.velocity_feedforward * setpoint_velocity + s.position_gain_per_s * (setpoint - q);
      const double error = demand - v;
      const double unsaturated = s.velocity_gain_nms * error + integral[i];
      double tau = std::clamp(unsaturated, -s.torque_limit_nm, s.torque_limit_nm);
      if (tau != unsaturated) {
        saturated = true;  // the integrator holds (conditional integration: no windup)
      } else if (s.velocity_integral_time_s > 0.0) {
        integral[i] += s.velocity_gain_nms / s.velocity_integral_time_s * error * dt;
      }
      applied[i] = tau;
      data->qfrc_applied[motor_v[j]] = tau;
    }
    mj_step(model.get(), data.get());
    ++stats.servo_ticks;
    stats.saturated_ticks += saturated ? 1U : 0U;
  }
};

MujocoArm::MujocoArm(const MujocoArmConfig& config, double period_s, std::size_t substeps)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.config = config;
  m.period_s = period_s;
  std::array<char, 1000> error{};
  const std::string where = "arm model '" + config.model_file + "'";
  const bool springs = elastic(config);
  if (!springs) {
    m.model.reset(mj_loadXML(config.model_file.c_str(), nullptr, error.data(),
                             static_cast<int>(error.size())));
  } else {
    // The model with the elastic joints added, loaded from memory (MuJoCo 2.2's VFS).
    const std::string xml = with_elastic_joints(config, where);
    const std::unique_ptr<mjVFS, VfsDeleter> vfs(new mjVFS);  // large: not on the stack
    mj_defaultVFS(vfs.get());
    const char* name = "elastic_arm.xml";
    if (mj_makeEmptyFileVFS(vfs.get(), name, static_cast<int>(xml.size())) != 0) {
      throw std::runtime_error(where + ": cannot hold the elastic model in memory");
    }
    std::memcpy(vfs->filedata[mj_findFileVFS(vfs.get(), name)], xml.data(), xml.size());
    m.model.reset(mj_loadXML(name, vfs.get(), error.data(), static_cast<int>(error.size())));
  }
  if (!m.model) {
    throw std::runtime_error(where + ": " + error.data());
  }
  const mjModel& model = *m.model;
  const auto expected_joints = static_cast<int>(
      control::kJoints + static_cast<std::size_t>(std::count_if(config.joint_stiffness.begin(),
                                                                config.joint_stiffness.end(),
                                                                [](double k) { return k > 0.0; })));
  if (model.njnt != expected_joints || model.nq != expected_joints) {
    std::ostringstream os;
    os << where << ": needs exactly 6 hinge joints j1..j6 (has " << model.njnt - expected_joints + 6
       << " joints)";
    throw std::runtime_error(os.str());
  }
  int previous = -1;
  for (std::size_t i = 0; i < control::kJoints; ++i) {
    const std::string expected = joint_name('j', i);
    const int j = mj_name2id(m.model.get(), mjOBJ_JOINT, expected.c_str());
    if (j < 0 || model.jnt_type[j] != mjJNT_HINGE || j <= previous) {
      std::ostringstream os;
      os << where << ": joint " << i << " must be the hinge '" << expected << "' (chain order)";
      throw std::runtime_error(os.str());
    }
    previous = j;
    m.motor_q[i] = model.jnt_qposadr[j];
    m.motor_v[i] = model.jnt_dofadr[j];
    const int e = mj_name2id(m.model.get(), mjOBJ_JOINT, joint_name('e', i).c_str());
    m.spring_q[i] = e >= 0 ? model.jnt_qposadr[e] : -1;
    m.spring_v[i] = e >= 0 ? model.jnt_dofadr[e] : -1;
  }
  m.dt = model.opt.timestep;
  if (std::abs(m.dt * config.servo_rate_hz - 1.0) > 1e-9) {
    std::ostringstream os;
    os << where << ": its timestep " << m.dt << " s must be one servo tick (1 / "
       << config.servo_rate_hz << " Hz)";
    throw std::runtime_error(os.str());
  }
  const double sub = period_s / static_cast<double>(substeps);
  const double steps = std::round(sub / m.dt);
  if (steps < 1.0 || std::abs(steps * m.dt - sub) > 1e-9 * sub) {
    std::ostringstream os;
    os << where << ": a substep of " << sub << " s is not a whole number of servo ticks of " << m.dt
       << " s";
    throw std::runtime_error(os.str());
  }
  m.steps_per_substep = static_cast<std::size_t>(steps);
  m.ticks_per_cycle = m.steps_per_substep * substeps;
  m.data.reset(mj_makeData(m.model.get()));
  m.queue.assign(config.dead_time_steps + 1, control::JointVector::Zero());
  reset(control::JointVector::Zero());
  // An elastic gear rings at sqrt(k / J) (J: the inertia its deflection moves, from the inverse
  // mass matrix at the zero pose). The spring is explicit in MuJoCo's Euler step: above
  // omega dt ~ 2 the simulation blows up; refused well before (omega dt <= 0.7).
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    if (m.spring_v[j] < 0) {
      continue;
    }
    const double f = m.elastic_hz[j];
    const double omega_dt = 2.0 * std::numbers::pi * f * m.dt;
    if (!(omega_dt <= 0.7)) {
      std::ostringstream os;
      os << where << ": joint " << j + 1 << "'s gear spring of " << config.joint_stiffness[j]
         << " N m/rad rings at " << f << " Hz: too stiff for the physics step of " << m.dt
         << " s (at most " << config.joint_stiffness[j] * 0.49 / (omega_dt * omega_dt)
         << " N m/rad, or a higher servo_rate_hz)";
      throw std::runtime_error(os.str());
    }
  }
}

MujocoArm::~MujocoArm() = default;
MujocoArm::MujocoArm(MujocoArm&&) noexcept = default;
MujocoArm& MujocoArm::operator=(MujocoArm&&) noexcept = default;

void MujocoArm::reset(const control::JointVector& q) noexcept {
  Impl& m = *impl_;
  mj_resetData(m.model.get(), m.data.get());
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    m.data->qpos[m.motor_q[j]] = q[static_cast<Eigen::Index>(j)];
  }
  mj_forward(m.model.get(), m.data.get());
  // An elastic joint at rest is deflected by what gravity pulls its link with: the spring's
  // k e balances it (a few fixed-point steps: the pull depends little on the deflection).
  for (int it = 0; it < 4; ++it) {
    bool any = false;
    for (std::size_t j = 0; j < control::kJoints; ++j) {
      if (m.spring_q[j] >= 0) {
        m.data->qpos[m.spring_q[j]] =
            -m.data->qfrc_bias[m.spring_v[j]] / m.config.joint_stiffness[j];
        any = true;
      }
    }
    if (!any) {
      break;
    }
    mj_forward(m.model.get(), m.data.get());
  }
  // Each elastic gear's frequency against the link it carries here: sqrt(k (M^-1)_ee) / 2 pi.
  std::array<mjtNum, 64> unit{};
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    m.elastic_hz[j] = 0.0;
    if (m.spring_v[j] < 0 || m.model->nv > static_cast<int>(unit.size())) {
      continue;
    }
    std::fill(unit.begin(), unit.end(), 0.0);
    unit[static_cast<std::size_t>(m.spring_v[j])] = 1.0;
    mj_solveM(m.model.get(), m.data.get(), unit.data(), unit.data(), 1);
    m.elastic_hz[j] =
        std::sqrt(m.config.joint_stiffness[j] * unit[static_cast<std::size_t>(m.spring_v[j])]) /
        (2.0 * std::numbers::pi);
  }
  // At rest the PIs' integral parts hold what gravity pulls with.
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    m.integral[static_cast<Eigen::Index>(j)] = m.data->qfrc_bias[m.motor_v[j]];
  }
  std::fill(m.queue.begin(), m.queue.end(), q);
  m.pending = q;
  m.from = q;
  m.to = q;
  m.tick = 0;
  m.applied = m.integral;
}

void MujocoArm::command(const control::JointVector& setpoint) noexcept {
  impl_->pending = setpoint;
}

void MujocoArm::begin_cycle() noexcept {
  Impl& m = *impl_;
  for (std::size_t i = m.queue.size() - 1; i > 0; --i) {
    m.queue[i] = m.queue[i - 1];
  }
  m.queue[0] = m.pending;
  m.from = m.to;
  m.to = m.queue.back();
  m.tick = 0;
}

void MujocoArm::substep() noexcept {
  for (std::size_t s = 0; s < impl_->steps_per_substep; ++s) {
    impl_->servo_tick();
  }
}

control::JointVector MujocoArm::position() const noexcept {
  control::JointVector q;
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    q[static_cast<Eigen::Index>(j)] = impl_->data->qpos[impl_->motor_q[j]];
  }
  return q;
}

control::JointVector MujocoArm::link_position() const noexcept {
  control::JointVector q = position();
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    if (impl_->spring_q[j] >= 0) {
      q[static_cast<Eigen::Index>(j)] += impl_->data->qpos[impl_->spring_q[j]];
    }
  }
  return q;
}

control::JointVector MujocoArm::velocity() const noexcept {
  control::JointVector v;
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    v[static_cast<Eigen::Index>(j)] = impl_->data->qvel[impl_->motor_v[j]];
  }
  return v;
}

control::JointVector MujocoArm::torque() const noexcept { return impl_->applied; }

const MujocoArmStats& MujocoArm::stats() const noexcept { return impl_->stats; }

std::array<double, control::kJoints> MujocoArm::elastic_frequencies_hz() const noexcept {
  return impl_->elastic_hz;
}

}  // namespace linetrack::drivers::sim
