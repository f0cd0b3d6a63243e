#include "episode.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <chrono>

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

namespace {

// State of the stage-2 brain during one episode.
struct BrainState {
  std::vector<double> in, hidden, out;      // network buffers
  std::vector<double> held;                 // s, p per actuator, sampled per cycle
  double cycle = 0.0;                       // D held for the current cycle
};

// Body-frame vector from a world vector, with the fuselage's xmat.
void to_body(const double* mat, const double* world, double* local) {
  for (int i = 0; i < 3; ++i)
    local[i] = mat[i] * world[0] + mat[3 + i] * world[1] + mat[6 + i] * world[2];
}

}  // namespace

Result run_episode(const Job& job, const EpisodeSettings& s) { return run_episode(job, s, nullptr); }

Result run_episode(const Job& job, const EpisodeSettings& s, std::vector<double>* inputs) {
  const Creature& c = *job.creature;
  const Brain* brain = job.path ? job.brain : nullptr;
  const Path* path = job.path;
  const mjModel* m = c.model;
  Result result;
  std::unique_ptr<mjData, DataDeleter> data(mj_makeData(m));
  if (!data) throw MujocoError("mj_makeData failed (model too large for its arena)");
  mjData* d = data.get();
  if (std::fabs(m->opt.timestep * s.substeps - s.control_dt) > 1e-9 * s.control_dt)
    throw std::invalid_argument("model timestep * substeps must equal control_dt");
  const int nu = static_cast<int>(c.actuators.size());
  const int n_points = nu ? static_cast<int>(c.actuators[0].points.size()) : 0;
  for (const Actuator& a : c.actuators)
    if (static_cast<int>(a.points.size()) != n_points || n_points < 1)
      throw std::invalid_argument("every controller needs the same number (>= 1) of points");
  if (!(c.cycle > 0.0)) throw std::invalid_argument("cycle duration must be positive");
  if (brain && (brain->n_out != 2 * nu + 4 || brain->n_in != 2 * nu + 13))
    throw std::invalid_argument("brain layout does not match the creature");
  mj_resetData(m, d);
  d->qpos[2] = s.altitude;
  d->qvel[0] = s.speed;
  d->qvel[3] = s.roll_rate;  // free joint: angular velocity in the body frame
  mj_forward(m, d);
  std::vector<double> targets(nu, 0.0);
  AeroScratch aero_scratch;
  TailPose tail_pose = c.tail_pose;
  BrainState bs;
  bs.held.assign(2 * nu, 0.0);
  bs.cycle = c.cycle;
  if (brain) {
    bs.in.assign(brain->n_in, 0.0);
    bs.hidden.assign(brain->n_hidden, 0.0);
    bs.out.assign(brain->n_out, 0.0);
  }
  const int b = c.fuselage.body;
  Recording& rec = result.recording;
  ClosestPoint closest;
  Vec3 target{0.0, 0.0, 0.0};
  double speed_now = s.speed;
  auto record = [&]() {
    record_row(m, d, targets, &rec);
    rec.tail_pose.insert(rec.tail_pose.end(), {tail_pose.bend, tail_pose.twist, tail_pose.spread});
    if (path) rec.path_target.insert(rec.path_target.end(), target.begin(), target.end());
    if (brain) rec.outputs.insert(rec.outputs.end(), bs.out.begin(), bs.out.end());
  };
  if (path) {
    closest = closest_point(*path, d->xipos + 3 * b, 0);
    target = target_point(*path, closest, speed_now);
  }
  if (s.record) {
    rec.nq = m->nq, rec.nv = m->nv, rec.nu = nu, rec.n_out = brain ? brain->n_out : 0;
    record();
  }
  const double z0 = d->qpos[2];
  double pos[3] = {d->qpos[0], d->qpos[1], d->qpos[2]};  // last sound body position
  double v_prev[3];
  point_velocity(m, d, b, d->xipos + 3 * b, v_prev);
  double time = 0.0;         // our own clock: MuJoCo resets d->time on divergence
  double cycle_start = 0.0;  // start of the current controller cycle
  double integral = 0.0;     // eq. 11 integral term
  double path_integral = 0.0;  // eq. 12 integral
  double dist_sum = 0.0, dist_max = 0.0, reached = 0.0;
  double speed_sum = 0.0;
  double power_sum = 0.0;    // sum over substeps of positive servo power
  long substeps_done = 0;
  EndReason end = EndReason::kTimeout;
  bool heading_failure = false;
  int step = 0;
  bool step1_done = false;  // mj_step1 already run on the current state
  auto sample_cycle = [&]() {
    if (!brain) return;  // stage 1: s = p = 0 and the genome's D throughout
    for (int i = 0; i < 2 * nu; ++i) bs.held[i] = bs.out[i];
    bs.cycle = std::clamp(c.cycle + bs.out[2 * nu + 3] * 0.5 * (s.cycle_max - s.cycle_min),
                          s.cycle_min, s.cycle_max);
  };
  while (step < s.steps && end == EndReason::kTimeout) {
    if (brain) {
      // network inputs from the state at the start of this control step
      const double* mat = d->xmat + 9 * b;
      const double* x = d->xipos + 3 * b;
      const double rel[3] = {target[0] - x[0], target[1] - x[1], target[2] - x[2]};
      double* in = bs.in.data();
      to_body(mat, rel, in);
      to_body(mat, v_prev, in + 3);
      if (s.gyro_gravity) {
        const double down[3] = {0.0, 0.0, -1.0};
        to_body(mat, down, in + 6);
      } else {
        to_body(mat, d->cvel + 6 * b, in + 6);
      }
      for (int i = 0; i < 3; ++i) {
        in[i] *= s.position_scale;
        in[3 + i] *= s.velocity_scale;
        in[6 + i] *= s.gyro_scale;
      }
      for (int i = 0; i < brain->n_out - 1; ++i) in[9 + i] = bs.out[i];  // previous outputs
      in[brain->n_in - 1] = 1.0;                                          // bias
      brain->forward(in, bs.hidden.data(), bs.out.data());
      const double* o = bs.out.data() + 2 * nu;
      // tail outputs act every control step
      tail_pose.bend = std::clamp(c.tail_pose.bend + o[0] * s.tail_bend_max, s.tail_bend_min,
                                  s.tail_bend_max);
      tail_pose.twist = o[1] * s.tail_twist_max;
      tail_pose.spread = std::clamp(
          c.tail_pose.spread + o[2] * 0.5 * (s.tail_spread_max - s.tail_spread_min),
          s.tail_spread_min, s.tail_spread_max);
    }
    for (int k = 0; k < s.substeps; ++k) {
      // a controller cycle starts (the first at t = 0): sample scaling, phase
      // and duration from the network's latest outputs and hold them
      if (step == 0 && k == 0) sample_cycle();
      while (time >= cycle_start + bs.cycle) {
        cycle_start += bs.cycle;
        sample_cycle();
      }
      if (!step1_done) mj_step1(m, d);
      step1_done = false;
      const double tau_cycle = time - cycle_start;
      // every controller shares the cycle and the number of control points:
      // find the cycle point once, per servo only where a phase warps time
      const CyclePoint shared = cycle_point(n_points, bs.cycle, tau_cycle);
      for (int j = 0; j < nu; ++j) {
        const Actuator& a = c.actuators[j];
        const double q = d->qpos[a.qposadr], qd = d->qvel[a.dofadr];
        const double scale = bs.held[2 * j], phase = bs.held[2 * j + 1];
        const CyclePoint at = phase == 0.0 ? shared
            : cycle_point(n_points, bs.cycle, time_warp(tau_cycle, phase, bs.cycle));
        const double u = controller_at(a.points.data(), n_points, at);
        targets[j] = (1.0 + scale) * a.amplitude * u;
        // torque limit inside the control law: move the target so the PD law
        // of the position servo yields exactly the clipped torque
        const double tau = std::clamp(a.kp * (targets[j] - q) - a.kv * qd, -a.tau_max, a.tau_max);
        d->ctrl[j] = q + (tau + a.kv * qd) / a.kp;
        power_sum += std::max(0.0, tau * qd);
      }
      if (s.aero.enabled) {
        apply_aero(m, d, s.aero, c.films, c.tail, tail_pose, c.fuselage, &aero_scratch);
      }
      if (inputs) {  // the benchmark replays these through bare mj_step
        inputs->insert(inputs->end(), d->ctrl, d->ctrl + m->nu);
        inputs->insert(inputs->end(), d->xfrc_applied, d->xfrc_applied + 6 * m->nbody);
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
    // positions and velocities of the new state, for the checks and fitness:
    // the next substep's mj_step1, done now (it depends on neither ctrl nor
    // xfrc_applied, so the flight is the same bit for bit)
    mj_step1(m, d);
    step1_done = true;
    if (diverged(d)) {  // mj_step1 checks positions and velocities
      end = EndReason::kBlowup;
      break;
    }
    if (max_body_speed(m, d) > s.blowup_speed) {
      end = EndReason::kBlowup;
      break;
    }
    ++step;
    const double* x = d->xipos + 3 * b;
    for (int i = 0; i < 3; ++i) pos[i] = d->qpos[i];
    double v[3];
    point_velocity(m, d, b, x, v);
    const double* w = d->cvel + 6 * b;
    const double wn = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    integral += (s.kb * v[0] - s.kc * wn) * s.control_dt;  // eq. 11, d_f = +x
    speed_now = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    speed_sum += speed_now;
    if (path) {
      closest = closest_point(*path, x, closest.segment);
      target = target_point(*path, closest, speed_now);
      const Vec3 dir = path->direction(closest.segment);
      const double vt = v[0] * dir[0] + v[1] * dir[1] + v[2] * dir[2];
      double to_t[3] = {target[0] - x[0], target[1] - x[1], target[2] - x[2]};
      const double tn = std::sqrt(to_t[0] * to_t[0] + to_t[1] * to_t[1] + to_t[2] * to_t[2]);
      double a_t = 0.0;
      if (tn > 1e-12) {
        for (int i = 0; i < 3; ++i) a_t += (v[i] - v_prev[i]) / s.control_dt * to_t[i] / tn;
      }
      // eq. 12: lower is better
      path_integral += (s.k1 * closest.distance - s.k2 * vt - s.k3 * a_t) * s.control_dt;
      dist_sum += closest.distance;
      dist_max = std::max(dist_max, closest.distance);
      // a path point is reached when passed close by, not when merely the
      // nearest to a creature flying elsewhere
      if (closest.distance <= s.reach_distance) reached = std::max(reached, closest.arc);
      const double* mat = d->xmat + 9 * b;
      const double heading = mat[0] * dir[0] + mat[3] * dir[1] + mat[6] * dir[2];
      if (time <= s.check_time + 1e-12 && heading <= 0.0) heading_failure = true;
    }
    for (int i = 0; i < 3; ++i) v_prev[i] = v[i];
    if (s.record) record();
    if (x[2] <= 0.0) {
      end = EndReason::kGround;
    } else if (path && s.end_at_path_end && path->length() > 0.0 &&
               closest.arc >= path->length()) {
      end = EndReason::kPathEnd;  // the closest point is the path's end: it is done
    } else if (heading_failure && s.abort_on_heading_failure) {
      end = EndReason::kCulled;
    } else if (!path && step == s.cull_step && s.ka * time + integral < s.cull_threshold) {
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
  if (path) {
    result.heading_failure = heading_failure;
    result.mean_path_distance = dist_sum / std::max(1, step);
    result.max_path_distance = dist_max;
    result.completion = path->length() > 0.0 ? reached / path->length() : 1.0;
    const double mean = t_sound > 0.0 ? path_integral / t_sound : 0.0;
    if (end == EndReason::kBlowup) {  // eq. 13
      result.group = Group::kBlowup;
      result.path_fitness = s.penalty_blowup + mean;
    } else if (heading_failure || end == EndReason::kGround) {
      result.group = Group::kHeadingFailure;
      result.path_fitness = s.penalty_heading + mean;
    } else {
      result.group = Group::kSurvivor;
      result.path_fitness = path_integral;
    }
  }
  return result;
}

double bare_steps(const Creature& c, const EpisodeSettings& s, int n) {
  ErrorGuard guard;
  const mjModel* m = c.model;
  // fly the real episode once, logging every substep's controls and forces ...
  EpisodeSettings logged = s;
  logged.steps = (n + s.substeps - 1) / s.substeps;
  logged.record = false;
  std::vector<double> inputs;
  run_episode(Job{&c, nullptr, nullptr}, logged, &inputs);
  const int width = m->nu + 6 * m->nbody;
  const int logged_steps = static_cast<int>(inputs.size() / width);
  if (logged_steps == 0) return 0.0;
  // ... then replay the same trajectory through bare mj_step, timed (from the
  // start again if the episode ended before n substeps)
  std::unique_ptr<mjData, DataDeleter> data(mj_makeData(m));
  mjData* d = data.get();
  double seconds = 0.0;
  for (int done = 0; done < n;) {
    mj_resetData(m, d);
    d->qpos[2] = s.altitude;
    d->qvel[0] = s.speed;
    d->qvel[3] = s.roll_rate;
    const int todo = std::min(n - done, logged_steps);
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < todo; ++i) {
      const double* row = inputs.data() + static_cast<size_t>(i) * width;
      mju_copy(d->ctrl, row, m->nu);
      mju_copy(d->xfrc_applied, row + m->nu, 6 * m->nbody);
      mj_step(m, d);
    }
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    done += todo;
  }
  return seconds;
}

std::vector<Result> run_batch(const std::vector<Job>& jobs, const EpisodeSettings& settings,
                              int threads) {
  ErrorGuard guard;
  std::vector<Result> results(jobs.size());
  std::atomic<size_t> next{0};
  auto worker = [&]() {
    for (size_t i = next++; i < jobs.size(); i = next++) {
      try {
        results[i] = run_episode(jobs[i], settings);
      } catch (const std::exception& e) {
        results[i] = Result();
        results[i].error = e.what();
        results[i].end_reason = EndReason::kBlowup;
        results[i].group = Group::kBlowup;
        results[i].path_fitness = settings.penalty_blowup;
      }
    }
  };
  const int n = std::max(1, std::min<int>(threads, static_cast<int>(jobs.size())));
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
