#include "episode.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <mutex>
#include <stdexcept>
#include <thread>

#include "control.h"

namespace patagia {
namespace {

struct MujocoError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

[[noreturn]] void throw_mujoco_error(const char* msg) { throw MujocoError(msg); }

// Divergence is detected from d->warning and reported as a blow-up result;
// MuJoCo's printed warning would only be noise.
void quiet_warning(const char*) {}

std::mutex guard_mutex;
int guard_depth = 0;
void (*saved_handler)(const char*) = nullptr;
void (*saved_warning)(const char*) = nullptr;

struct DataDeleter {
  void operator()(mjData* d) const { mj_deleteData(d); }
};

bool diverged(const mjData* d) {
  return d->warning[mjWARN_BADQACC].number > 0 || d->warning[mjWARN_BADQVEL].number > 0 ||
         d->warning[mjWARN_BADQPOS].number > 0 || d->warning[mjWARN_BADCTRL].number > 0;
}

// Fastest body speed; NaN-propagating (returns +inf on NaN).
double max_body_speed(const mjModel* m, const mjData* d) {
  double fastest = 0.0;
  for (int b = 1; b < m->nbody; ++b) {
    double v[3];
    point_velocity(m, d, b, d->xipos + 3 * b, v);
    const double s = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (!(s == s)) return std::numeric_limits<double>::infinity();
    fastest = std::max(fastest, s);
  }
  return fastest;
}

void record_row(const mjModel* m, const mjData* d, const std::vector<double>& targets,
                Recording* rec) {
  rec->time.push_back(d->time);
  rec->qpos.insert(rec->qpos.end(), d->qpos, d->qpos + m->nq);
  rec->qvel.insert(rec->qvel.end(), d->qvel, d->qvel + m->nv);
  rec->target.insert(rec->target.end(), targets.begin(), targets.end());
  rec->energy.push_back(d->energy[0] + d->energy[1]);
}

}  // namespace

ErrorGuard::ErrorGuard() {
  std::lock_guard<std::mutex> lock(guard_mutex);
  if (guard_depth++ == 0) {
    saved_handler = mju_user_error;
    saved_warning = mju_user_warning;
    mju_user_error = throw_mujoco_error;
    mju_user_warning = quiet_warning;
  }
  previous_ = saved_handler;
}

ErrorGuard::~ErrorGuard() {
  std::lock_guard<std::mutex> lock(guard_mutex);
  if (--guard_depth == 0) {
    mju_user_error = previous_;
    mju_user_warning = saved_warning;
  }
}

Result run_episode(const Creature& c, const EpisodeSettings& s) {
  const mjModel* m = c.model;
  Result result;
  std::unique_ptr<mjData, DataDeleter> data(mj_makeData(m));
  if (!data) throw MujocoError("mj_makeData failed (model too large for its arena)");
  mjData* d = data.get();
  if (std::fabs(m->opt.timestep * s.substeps - s.control_dt) > 1e-9 * s.control_dt)
    throw std::invalid_argument("model timestep * substeps must equal control_dt");
  mj_resetData(m, d);
  d->qpos[2] = s.altitude;
  d->qvel[0] = s.speed;
  const int nu = static_cast<int>(c.actuators.size());
  std::vector<double> targets(nu, 0.0);
  std::vector<Patch> tail_scratch;
  Recording& rec = result.recording;
  if (s.record) {
    rec.nq = m->nq, rec.nv = m->nv, rec.nu = nu;
    mj_forward(m, d);
    record_row(m, d, targets, &rec);
  }
  const int b = c.fuselage.body;
  const double z0 = d->qpos[2];
  double pos[3] = {d->qpos[0], d->qpos[1], d->qpos[2]};  // last sound body position
  double time = 0.0;         // our own clock: MuJoCo resets d->time on divergence
  double integral = 0.0;     // eq. 11 integral term
  double speed_sum = 0.0;
  double power_sum = 0.0;    // sum over substeps of positive servo power
  long substeps_done = 0;
  EndReason end = EndReason::kTimeout;
  int step = 0;
  while (step < s.steps && end == EndReason::kTimeout) {
    for (int k = 0; k < s.substeps; ++k) {
      mj_step1(m, d);
      for (int j = 0; j < nu; ++j) {
        const Actuator& a = c.actuators[j];
        const double q = d->qpos[a.qposadr], qd = d->qvel[a.dofadr];
        const double u = controller(a.points.data(), static_cast<int>(a.points.size()),
                                    c.cycle, time);
        targets[j] = a.amplitude * u;
        // torque limit inside the control law: move the target so the PD law
        // of the position servo yields exactly the clipped torque
        const double tau = std::clamp(a.kp * (targets[j] - q) - a.kv * qd, -a.tau_max, a.tau_max);
        d->ctrl[j] = q + (tau + a.kv * qd) / a.kp;
        power_sum += std::max(0.0, tau * qd);
      }
      if (s.aero.enabled) {
        apply_aero(m, d, s.aero, c.films, c.tail, c.tail_pose, c.fuselage, &tail_scratch);
      }
      mj_step2(m, d);
      time = (static_cast<double>(step) * s.substeps + k + 1) * m->opt.timestep;
      ++substeps_done;
      if (diverged(d)) {
        end = EndReason::kBlowup;
        break;
      }
    }
    if (end == EndReason::kBlowup) break;
    // positions and velocities of the new state, for the checks and eq. 11
    if (s.record) {
      mj_forward(m, d);
    } else {
      mj_kinematics(m, d);
      mj_comPos(m, d);
      mj_comVel(m, d);
    }
    if (max_body_speed(m, d) > s.blowup_speed) {
      end = EndReason::kBlowup;
      break;
    }
    ++step;
    for (int i = 0; i < 3; ++i) pos[i] = d->qpos[i];
    double v[3];
    point_velocity(m, d, b, d->xipos + 3 * b, v);
    const double* w = d->cvel + 6 * b;
    const double wn = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    integral += (s.kb * v[0] - s.kc * wn) * s.control_dt;  // eq. 11, d_f = +x
    speed_sum += std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (s.record) record_row(m, d, targets, &rec);
    if (d->xipos[3 * b + 2] <= 0.0) {
      end = EndReason::kGround;
    } else if (step == s.cull_step && s.ka * time + integral < s.cull_threshold) {
      end = EndReason::kCulled;
    }
  }
  result.steps = step;
  result.end_reason = end;
  result.time_aloft = time;
  // eq. 11; a blow-up keeps only its time aloft (no credit for exploding speed)
  result.fitness = s.ka * time + (end == EndReason::kBlowup ? 0.0 : integral);
  result.distance_forward = pos[0];
  for (int i = 0; i < 3; ++i) result.final_position[i] = pos[i];
  result.mean_speed = speed_sum / std::max(1, step);
  const double t_sound = step * s.control_dt;
  result.mean_sink_rate = t_sound > 0.0 ? (pos[2] - z0) / t_sound : 0.0;
  result.mean_power_per_kg = substeps_done > 0 ? power_sum / substeps_done / c.mass : 0.0;
  if (!std::isfinite(result.mean_power_per_kg)) result.mean_power_per_kg = 0.0;
  return result;
}

std::vector<Result> run_batch(const std::vector<const Creature*>& creatures,
                              const EpisodeSettings& settings, int threads) {
  ErrorGuard guard;
  std::vector<Result> results(creatures.size());
  std::atomic<size_t> next{0};
  auto worker = [&]() {
    for (size_t i = next++; i < creatures.size(); i = next++) {
      try {
        results[i] = run_episode(*creatures[i], settings);
      } catch (const std::exception& e) {
        results[i] = Result();
        results[i].error = e.what();
        results[i].end_reason = EndReason::kBlowup;
      }
    }
  };
  const int n = std::max(1, std::min<int>(threads, static_cast<int>(creatures.size())));
  if (n == 1) {
    worker();
  } else {
    std::vector<std::thread> pool;
    for (int t = 0; t < n; ++t) pool.emplace_back(worker);
    for (auto& th : pool) th.join();
  }
  return results;
}

}  // namespace patagia
