// One flight of one creature: physics substeps, periodic controllers, servo
// torque limits, aerodynamics, stage-1 fitness (eq. 11) and early ends; and a
// pool that flies many episodes on threads.
#pragma once

#include <limits>
#include <string>
#include <vector>

#include <mujoco/mujoco.h>

#include "aero.h"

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

enum class EndReason { kTimeout = 0, kGround = 1, kBlowup = 2, kCulled = 3 };

struct EpisodeSettings {
  double control_dt = 0.05;  // control and fitness step, s (the paper's step)
  int substeps = 10;         // physics substeps per control step
  int steps = 500;           // control steps per episode
  double ka = 20.0, kb = 1.0, kc = 2.0;  // eq. 11 weights (Table 1)
  double altitude = 1000.0;  // start height, m
  double speed = 50.0;       // initial forward push, m/s
  double blowup_speed = 1000.0;  // any body faster than this: blow-up
  int cull_step = -1;        // control step of the interim cull; <0 disables
  double cull_threshold = -std::numeric_limits<double>::infinity();
  bool record = false;
  AeroParams aero;
};

// Per control step (row 0 is the initial state): time, qpos, qvel, joint
// targets, total mechanical energy (when the model enables it).
struct Recording {
  int nq = 0, nv = 0, nu = 0;
  std::vector<double> time, qpos, qvel, target, energy;
};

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
};

Result run_episode(const Creature& creature, const EpisodeSettings& settings);

// Flies every creature; results[i] belongs to creatures[i] whatever `threads`.
std::vector<Result> run_batch(const std::vector<const Creature*>& creatures,
                              const EpisodeSettings& settings, int threads);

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
