// One flight of one creature: physics substeps, periodic controllers, servo
// torque limits, aerodynamics, stage-1 fitness (eq. 11) and early ends; and a
// pool that flies many episodes on threads.
#pragma once

#include <limits>
#include <string>
#include <vector>

#include <mujoco/mujoco.h>

#include "aero.h"
#include "control.h"
#include "path.h"

namespace patagia {

// A PD position servo on one hinge joint, driven by one periodic controller.
struct Actuator {
  int qposadr = 0;
  int dofadr = 0;
  double amplitude = 0.0;  // joint target = amplitude * U(t) (deviation from neutral)
  double kp = 0.0;
  double kv = 0.0;
  double tau_max = 0.0;    // servo torque limit, N m
  std::vector<double> points;  // control points in [-1, 1]
};

// Everything the episode needs besides the MuJoCo model (which it does not own).
struct Creature {
  const mjModel* model = nullptr;
  Fuselage fuselage;
  Tail tail;
  TailPose tail_pose;            // neutral pose (held in stage 1)
  std::vector<Patch> films;      // film patches, each in its child's frame
  std::vector<Actuator> actuators;
  double cycle = 0.4;            // controller cycle duration D, s
  double mass = 1.0;             // total mass, kg
};

// kPathEnd: a stage-2 flight passed its path's last point (end_at_path_end)
enum class EndReason { kTimeout = 0, kGround = 1, kBlowup = 2, kCulled = 3, kPathEnd = 4 };

struct EpisodeSettings {
  double control_dt = 0.05;  // control and fitness step, s (the paper's step)
  int substeps = 10;         // physics substeps per control step
  int steps = 500;           // control steps per episode
  double ka = 20.0, kb = 1.0, kc = 2.0;  // eq. 11 weights (Table 1)
  double altitude = 1000.0;  // start height, m
  double speed = 50.0;       // initial forward push, m/s
  double roll_rate = 0.0;    // initial roll rate about the forward axis, rad/s
  double blowup_speed = 1000.0;  // any body faster than this: blow-up
  int cull_step = -1;        // control step of the interim cull; <0 disables
  double cull_threshold = -std::numeric_limits<double>::infinity();
  bool record = false;
  AeroParams aero;

  // stage 2 (used when an episode has a brain and a path)
  double k1 = 1.0, k2 = 3.0, k3 = 2.0;      // eq. 12 weights (Table 1)
  double penalty_heading = 1e6;              // P (eq. 13)
  double penalty_blowup = 2e6;               // Q (eq. 13)
  double check_time = 0.0;                   // heading checked while t <= check_time
  double reach_distance = 20.0;              // completion counts path points passed this close
  bool abort_on_heading_failure = false;     // true: end the flight at the failure
  bool end_at_path_end = true;               // end the flight once the path is done
  double cycle_min = 0.2, cycle_max = 0.6;   // D output: D0 + o * (max - min) / 2, clipped
  double tail_bend_min = -0.5235987755982988, tail_bend_max = 0.5235987755982988;
  double tail_twist_max = 0.5235987755982988;
  double tail_spread_min = 0.5235987755982988, tail_spread_max = 2.0943951023931953;
  double position_scale = 0.02;              // network input scale for the target, 1/m
  double velocity_scale = 0.02;              // ... for the velocity, s/m
  double gyro_scale = 1.0;                   // ... for the gyro
  bool gyro_gravity = false;                 // gyro: false body angular velocity, true
                                             // the gravity direction in body axes
};

// One flight: a creature, and for stage 2 a brain and a path to follow.
struct Job {
  const Creature* creature = nullptr;
  const Brain* brain = nullptr;
  const Path* path = nullptr;
};

// Per control step (row 0 is the initial state): time, qpos, qvel, joint
// targets, total mechanical energy (when the model enables it).
struct Recording {
  int nq = 0, nv = 0, nu = 0, n_out = 0;
  std::vector<double> time, qpos, qvel, target, energy;
  std::vector<double> path_target, outputs;  // stage 2: target point (3), network outputs
  std::vector<double> tail_pose;             // bend, twist, spread in force at each row
};

enum class Group { kSurvivor = 0, kHeadingFailure = 1, kBlowup = 2 };

struct Result {
  double fitness = 0.0;
  double time_aloft = 0.0;
  EndReason end_reason = EndReason::kTimeout;
  double distance_forward = 0.0;
  double mean_speed = 0.0;
  double mean_sink_rate = 0.0;       // mean vertical velocity, m/s (negative: descending)
  double mean_power_per_kg = 0.0;    // mean positive servo power / total mass, W/kg
  double final_position[3] = {0.0, 0.0, 0.0};
  int steps = 0;
  std::string error;                 // non-empty: a MuJoCo error stopped the flight
  Recording recording;
  // stage 2
  double path_fitness = 0.0;         // eq. 12-13, lower is better
  Group group = Group::kSurvivor;
  bool heading_failure = false;
  double mean_path_distance = 0.0, max_path_distance = 0.0;
  double completion = 0.0;           // fraction of the path's arc length reached (passed
                                     // within reach_distance)
};

Result run_episode(const Job& job, const EpisodeSettings& settings);
// As above; when `inputs` is given, appends every substep's ctrl and
// xfrc_applied (nu + 6 nbody values) to it.
Result run_episode(const Job& job, const EpisodeSettings& settings, std::vector<double>* inputs);

// Flies every job; results[i] belongs to jobs[i] whatever `threads`.
std::vector<Result> run_batch(const std::vector<Job>& jobs, const EpisodeSettings& settings,
                              int threads);

// Seconds for n bare mj_step calls on the creature's model, replaying the controls
// and forces of the first n substeps of its real episode (same trajectory,
// same constraint load), so the loop's own cost is what the ratio shows.
double bare_steps(const Creature& creature, const EpisodeSettings& settings, int n);

// Routes mju_user_error to a C++ exception while alive (restores on exit).
class ErrorGuard {
 public:
  ErrorGuard();
  ~ErrorGuard();
  ErrorGuard(const ErrorGuard&) = delete;
  ErrorGuard& operator=(const ErrorGuard&) = delete;

 private:
  void (*previous_)(const char*);
};

}  // namespace patagia
