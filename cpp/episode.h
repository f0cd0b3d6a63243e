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
  std::vector<double> fourier;  // with a Fourier controller: its coefficients, else empty
};

// Everything the episode needs besides the MuJoCo model (which it does not own).
struct Creature {
  const mjModel* model = nullptr;
  Cylinder fuselage;
  std::vector<Cylinder> spars;   // wing spars that feel the air (aero.spar_drag), or none
  Tail tail;
  TailPose tail_pose;            // neutral pose (held in stage 1)
  std::vector<Patch> films;      // film patches, each in its child's frame
  std::vector<FilmTriangle> film_triangles;  // what `films` was cut from
  int film_subdivisions = 0;
  std::vector<Actuator> actuators;
  bool fourier_controller = false;  // sim.controller = "fourier" (control.h), else eq. 1
  double cycle = 0.0;            // controller cycle duration D, s
  double mass = 0.0;             // total mass, kg
};

// What development (Python) hands the core to build a Creature, field by
// field: flat arrays with one entry per film triangle or per actuator.
struct CreatureSpec {
  int fuselage_body = 0;
  double fuselage_radius = 0.0, fuselage_length = 0.0;
  double tail_radius = 0.0;              // 0: no tail
  Vec3 tail_vertex{};                    // fan vertex, fuselage frame
  double tail_bend = 0.0, tail_twist = 0.0, tail_spread = 0.0;  // neutral pose
  std::vector<double> film_vertices;     // (F, 3, 3): each triangle's vertices, child frame
  std::vector<int> film_body;            // (F,): the child body of each triangle
  int film_subdivisions = 0;             // each triangle is cut into n * n patches
  bool film_shielding = false;           // scale each patch by its exposed fraction at rest
  std::vector<int> spar_body;            // (S,) wing bodies whose spar feels eqs. 7-10, or none
  std::vector<double> spar_radius, spar_length;  // (S,) each spar's capsule, along body z
  std::vector<int> act_qposadr, act_dofadr;  // (A,) per actuator
  std::vector<double> act_amplitude, act_kp, act_kv, act_tau_max;  // (A,)
  std::vector<double> act_points;        // (A, Nc) control points, row-major
  bool fourier_controller = false;       // the Fourier controller (control.h), not eq. 1
  double cycle = 0.0;                    // D, s
  double mass = 0.0;                     // kg
};

// The creature of `spec` on `model`. Throws std::invalid_argument when the
// arrays do not fit together, an index is not one of the model's (bodies,
// qpos and dof addresses; the model's first joint must be the fuselage's free
// joint), or a number is not finite or of its sign. (A cycle shorter than a
// physics substep makes each flight an error result, as the settings do.)
Creature make_creature(const mjModel* model, const CreatureSpec& spec);

// kPathEnd: a stage-2 flight passed its path's last point (end_at_path_end).
// Their names ("timeout", ...) are bound once, in bindings.cc.
enum class EndReason { kTimeout = 0, kGround = 1, kBlowup = 2, kCulled = 3, kPathEnd = 4 };

// No defaults here: Table 1 and the rest live in config.py, and Python
// (episode_settings) sets every field; NaN, 0 or false until then. A flight
// refuses (an error result naming the field) a field it uses that is not a
// finite number (blowup_speed may be +inf, cull_threshold -inf), ranges out of
// order, or a cycle (the creature's, cycle_min) shorter than a physics substep.
struct EpisodeSettings {
  static constexpr double kUnset = std::numeric_limits<double>::quiet_NaN();
  double control_dt = kUnset;  // control and fitness step, s (the paper's step)
  int substeps = 0;            // physics substeps per control step
  int steps = 0;               // control steps per episode
  double ka = kUnset, kb = kUnset, kc = kUnset;  // eq. 11 weights
  double altitude = kUnset;    // start height, m
  double speed = kUnset;       // initial forward push, m/s
  double roll_rate = kUnset;   // initial roll rate about the forward axis, rad/s
  double blowup_speed = kUnset;  // any body faster than this: blow-up
  int cull_step = 0;           // control step of the interim cull; <= 0 disables
  double cull_threshold = kUnset;
  bool record = false;
  AeroParams aero;

  // stage 2 (used when an episode has a brain and a path)
  double k1 = kUnset, k2 = kUnset, k3 = kUnset;  // eq. 12 weights
  double penalty_heading = kUnset;           // P (eq. 13)
  double penalty_blowup = kUnset;            // Q (eq. 13)
  double check_time = kUnset;                // heading checked while t <= check_time
  double reach_distance = kUnset;            // completion counts path points passed this close
  bool abort_on_heading_failure = false;     // true: end the flight at the failure
  bool end_at_path_end = false;              // true: end the flight once the path is done
  double cycle_min = kUnset, cycle_max = kUnset;  // D output: D0 + o * (max - min) / 2, clipped
  double tail_bend_min = kUnset, tail_bend_max = kUnset;
  double tail_twist_max = kUnset;
  double tail_spread_min = kUnset, tail_spread_max = kUnset;
  double position_scale = kUnset;            // network input scale for the target, 1/m
  double velocity_scale = kUnset;            // ... for the velocity, s/m
  double gyro_scale = kUnset;                // ... for the gyro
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

// Names bound once, in bindings.cc, like EndReason's.
enum class Group { kSurvivor = 0, kHeadingFailure = 1, kBlowup = 2 };

struct Result {
  double fitness = 0.0;
  double time_aloft = 0.0;
  EndReason end_reason = EndReason::kTimeout;
  double distance_forward = 0.0;     // m along the start's forward axis (+x)
  double mean_speed = 0.0;           // m/s
  double mean_sink_rate = 0.0;       // mean vertical velocity, m/s (negative: descending)
  double mean_power_per_kg = 0.0;    // mean positive servo power / total mass, W/kg
  Vec3 final_position{};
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

// A NaN network output, or a servo control or aerodynamic force that is not
// finite, ends the flight as a blow-up before it reaches MuJoCo.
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

// Aerodynamic force and torque on every body about its centre of mass,
// (nbody, 6) row-major, at the state (qpos, qvel) of the creature's model
// with the tail in `pose`.
std::vector<double> aero_wrench(const Creature& creature, const double* qpos,
                                const double* qvel, const AeroParams& params,
                                const TailPose& pose);

// The exposed fraction of each film patch (in `films` order) with the
// creature's model at `qpos` (film_exposure in aero.h): what film shielding
// uses at the rest pose, and the measure of how it changes in flight.
std::vector<double> film_exposure_at(const Creature& creature, const double* qpos);

// While alive: mju_user_error raises a C++ exception, MuJoCo's warnings are
// quiet and its stage timers (mjcb_time) are off; all restored on exit.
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
