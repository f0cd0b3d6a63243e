#include "episode.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <memory>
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
// MuJoCo times its pipeline's stages through mjcb_time, which the mujoco
// Python package sets; nothing in the core reads those timers, and the
// clock calls cost about 1 µs a substep (2.5% of an evolved creature's), so
// the callback is off while the core runs (bare mj_step's benchmark too).
mjfTime saved_time = nullptr;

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

// Every value finite (no NaN, no infinity): v * 0 is 0 for a finite v and NaN
// otherwise (no -ffast-math, so the compiler keeps it), summed on four
// independent chains; cheap enough for every substep (about 30 ns for 120).
bool all_finite(const double* v, int n) {
  double z[4] = {0.0, 0.0, 0.0, 0.0};
  int i = 0;
  for (; i + 4 <= n; i += 4)
    for (int k = 0; k < 4; ++k) z[k] += v[i + k] * 0.0;
  for (; i < n; ++i) z[0] += v[i] * 0.0;
  return (z[0] + z[1]) + (z[2] + z[3]) == 0.0;
}

bool all_finite(const std::vector<double>& v) {
  return all_finite(v.data(), static_cast<int>(v.size()));
}

// The numbers handed to the core are checked once, where they come in: what
// the loop then computes from them stays finite and every index in range.
void require(bool ok, const char* what) {
  if (!ok) throw std::invalid_argument(what);
}

void require_finite(double value, const char* owner, const char* name) {
  if (!std::isfinite(value))
    throw std::invalid_argument(std::string(owner) + "." + name + " must be a finite number");
}

void check_aero(const AeroParams& p) {
  if (!p.enabled) return;
  for (const auto& [name, value] :
       {std::pair<const char*, double>{"rho", p.rho}, {"cl0", p.cl0}, {"cl_slope", p.cl_slope},
        {"alpha_stall", p.alpha_stall}, {"stall_sharpness", p.stall_sharpness},
        {"cd0", p.cd0}, {"induced", p.induced}, {"cd_max", p.cd_max},
        {"body_cd", p.body_cd}})
    require_finite(value, "aero", name);
}

// Every index of the spec is one of the model's, every number finite and of
// its sign.
void check_spec(const mjModel* m, const CreatureSpec& spec) {
  require(m != nullptr, "creature: no model");
  auto body = [m](int b) { return b >= 1 && b < m->nbody; };
  require(body(spec.fuselage_body), "creature: fuselage_body is not a body of the model");
  // the start state and the measured position are the free joint's qpos and qvel
  require(m->njnt >= 1 && m->jnt_type[0] == mjJNT_FREE && m->jnt_qposadr[0] == 0 &&
              m->jnt_dofadr[0] == 0 && m->jnt_bodyid[0] == spec.fuselage_body,
          "creature: the model's first joint must be the fuselage's free joint");
  for (const auto& [name, value] :
       {std::pair<const char*, double>{"fuselage_radius", spec.fuselage_radius},
        {"fuselage_length", spec.fuselage_length}, {"tail_radius", spec.tail_radius},
        {"tail_bend", spec.tail_bend}, {"tail_twist", spec.tail_twist},
        {"tail_spread", spec.tail_spread}, {"tail_vertex[0]", spec.tail_vertex[0]},
        {"tail_vertex[1]", spec.tail_vertex[1]}, {"tail_vertex[2]", spec.tail_vertex[2]}})
    require_finite(value, "creature", name);
  require(spec.fuselage_radius >= 0.0 && spec.fuselage_length >= 0.0 && spec.tail_radius >= 0.0,
          "creature: fuselage and tail sizes must be >= 0");
  require(all_finite(spec.film_vertices), "creature.film_vertices must be finite numbers");
  for (int b : spec.film_body)
    require(body(b), "creature: a film_body entry is not a body of the model");
  require(spec.film_subdivisions >= 0 && spec.film_subdivisions <= 1000,
          "creature.film_subdivisions must be in [0, 1000]");
  require(spec.spar_radius.size() == spec.spar_body.size() &&
              spec.spar_length.size() == spec.spar_body.size(),
          "creature: spar_body, spar_radius and spar_length must have one entry per spar");
  for (int b : spec.spar_body)
    require(body(b) && b != spec.fuselage_body, "creature: a spar_body entry is not a wing body");
  for (size_t k = 0; k < spec.spar_body.size(); ++k)
    require(std::isfinite(spec.spar_radius[k]) && spec.spar_radius[k] >= 0.0 &&
                std::isfinite(spec.spar_length[k]) && spec.spar_length[k] >= 0.0,
            "creature: spar sizes must be finite numbers >= 0");
  const size_t na = spec.act_qposadr.size();
  require(na <= static_cast<size_t>(m->nu), "creature: more actuators than the model has");
  for (size_t j = 0; j < na && j < spec.act_dofadr.size(); ++j)
    require(spec.act_qposadr[j] >= 0 && spec.act_qposadr[j] < m->nq &&
            spec.act_dofadr[j] >= 0 && spec.act_dofadr[j] < m->nv,
            "creature: an actuator's qposadr or dofadr is not one of the model's");
  require(all_finite(spec.act_amplitude) && all_finite(spec.act_kp) && all_finite(spec.act_kv) &&
          all_finite(spec.act_tau_max) && all_finite(spec.act_points),
          "creature: actuator amplitudes, gains, torque limits and control points must be "
          "finite numbers");
  for (double kp : spec.act_kp) require(kp > 0.0, "creature.act_kp must be > 0");
  for (double kv : spec.act_kv) require(kv >= 0.0, "creature.act_kv must be >= 0");
  for (double t : spec.act_tau_max) require(t >= 0.0, "creature.act_tau_max must be >= 0");
  require_finite(spec.cycle, "creature", "cycle");  // each flight checks it against its substep
  require(std::isfinite(spec.mass) && spec.mass > 0.0, "creature.mass must be a finite number > 0");
}

}  // namespace

ErrorGuard::ErrorGuard() {
  std::lock_guard<std::mutex> lock(guard_mutex);
  if (guard_depth++ == 0) {
    saved_handler = mju_user_error;
    saved_warning = mju_user_warning;
    saved_time = mjcb_time;
    mju_user_error = throw_mujoco_error;
    mju_user_warning = quiet_warning;
    mjcb_time = nullptr;
  }
  previous_ = saved_handler;
}

ErrorGuard::~ErrorGuard() {
  std::lock_guard<std::mutex> lock(guard_mutex);
  if (--guard_depth == 0) {
    mju_user_error = previous_;
    mju_user_warning = saved_warning;
    mjcb_time = saved_time;
  }
}

Creature make_creature(const mjModel* model, const CreatureSpec& spec) {
  check_spec(model, spec);
  Creature c;
  c.model = model;
  c.fuselage = {spec.fuselage_body, spec.fuselage_radius, spec.fuselage_length, 0};
  for (size_t k = 0; k < spec.spar_body.size(); ++k)
    c.spars.push_back({spec.spar_body[k], spec.spar_radius[k], spec.spar_length[k], 2});
  c.tail.radius = spec.tail_radius;
  c.tail.vertex = spec.tail_vertex;
  c.tail_pose = {spec.tail_bend, spec.tail_twist, spec.tail_spread};
  const size_t nf = spec.film_body.size();
  if (spec.film_vertices.size() != nf * 9)
    throw std::invalid_argument("film_vertices must be (F, 3, 3) for F film_body entries");
  for (size_t f = 0; f < nf; ++f) {
    const double* v = spec.film_vertices.data() + 9 * f;
    c.film_triangles.push_back(
        {spec.film_body[f], {v[0], v[1], v[2]}, {v[3], v[4], v[5]}, {v[6], v[7], v[8]}});
    const FilmTriangle& t = c.film_triangles.back();
    subdivide_triangle(t.body, t.v0, t.v1, t.v2, spec.film_subdivisions, &c.films);
  }
  c.film_subdivisions = spec.film_subdivisions;
  if (spec.film_shielding) {
    // at the rest pose, once per creature (docs/model.md, "Film shielding")
    const std::vector<double> exposed = film_exposure_at(c, model->qpos0);
    for (size_t k = 0; k < exposed.size(); ++k) c.films[k].exposed = exposed[k];
  }
  const size_t na = spec.act_qposadr.size();
  if (spec.act_dofadr.size() != na || spec.act_amplitude.size() != na ||
      spec.act_kp.size() != na || spec.act_kv.size() != na || spec.act_tau_max.size() != na)
    throw std::invalid_argument("actuator arrays must all have one entry per actuator");
  const size_t np = na ? spec.act_points.size() / na : 0;
  if (spec.act_points.size() != na * np) throw std::invalid_argument("act_points must be (A, Nc)");
  if (spec.fourier_controller && np > static_cast<size_t>(kMaxFourierPoints))
    throw std::invalid_argument("a Fourier controller takes at most 32 control points");
  c.fourier_controller = spec.fourier_controller;
  for (size_t j = 0; j < na; ++j) {
    Actuator a;
    a.qposadr = spec.act_qposadr[j];
    a.dofadr = spec.act_dofadr[j];
    a.amplitude = spec.act_amplitude[j];
    a.kp = spec.act_kp[j];
    a.kv = spec.act_kv[j];
    a.tau_max = spec.act_tau_max[j];
    a.points.assign(spec.act_points.begin() + j * np, spec.act_points.begin() + (j + 1) * np);
    if (spec.fourier_controller) {
      a.fourier.resize(np);
      fourier_coefficients(a.points.data(), static_cast<int>(np), a.fourier.data());
    }
    c.actuators.push_back(std::move(a));
  }
  c.cycle = spec.cycle;
  c.mass = spec.mass;
  return c;
}

namespace {

// Body-frame vector from a world vector, with the fuselage's xmat.
void to_body(const double* mat, const double* world, double* local) {
  for (int i = 0; i < 3; ++i)
    local[i] = mat[i] * world[0] + mat[3 + i] * world[1] + mat[6 + i] * world[2];
}

// The start state: at `altitude`, pushed forward at `speed` and rolling at
// `roll_rate` (free joint: angular velocity in the body frame).
void set_start_state(const mjModel* m, mjData* d, const EpisodeSettings& s) {
  mj_resetData(m, d);
  d->qpos[2] = s.altitude;
  d->qvel[0] = s.speed;
  d->qvel[3] = s.roll_rate;
}

// One episode, step by step: run() is the loop, each named step below one
// part of it. Every sum keeps the order of operations of the loop as it was
// one function, so a flight is the same bit for bit.
class Flight {
 public:
  Flight(const Job& job, const EpisodeSettings& s, std::vector<double>* inputs)
      : c_(*job.creature), brain_(job.path ? job.brain : nullptr), path_(job.path),
        s_(s), m_(c_.model), inputs_(inputs) {}

  Result run() {
    data_.reset(mj_makeData(m_));
    if (!data_) throw MujocoError("mj_makeData failed (model too large for its arena)");
    d_ = data_.get();
    check();
    start();
    while (step_ < s_.steps && end_ == EndReason::kTimeout) {
      // a blow-up ends the flight: outputs, controls, forces or state not finite
      if ((brain_ && !think()) || !fly_substeps() || !measure()) break;
      ++step_;
      score();
      if (s_.record) record();
      end_ = early_end();
    }
    return finish();
  }

 private:
  // The creature, brain and settings fit together.
  void check() {
    const double dt = m_->opt.timestep;
    require(s_.substeps >= 1 && s_.control_dt > 0.0 && std::isfinite(s_.control_dt) &&
                std::fabs(dt * s_.substeps - s_.control_dt) <= 1e-9 * s_.control_dt,
            "model timestep * substeps must equal control_dt");
    check_settings();
    nu_ = static_cast<int>(c_.actuators.size());
    n_points_ = nu_ ? static_cast<int>(c_.actuators[0].points.size()) : 0;
    for (const Actuator& a : c_.actuators)
      if (static_cast<int>(a.points.size()) != n_points_ || n_points_ < 1)
        throw std::invalid_argument("every controller needs the same number (>= 1) of points");
    // at most one controller cycle starts per substep (a 1e-300 s cycle hung)
    require(c_.cycle >= dt, "cycle duration must be at least one physics substep");
    if (brain_ && (brain_->layout.n_wing != nu_ ||
                   !brain_->layout.fits(brain_->n_in, brain_->n_out)))
      throw std::invalid_argument("brain layout does not match the creature");
  }

  // Every setting the flight uses is a finite number (blowup_speed may be
  // +inf, cull_threshold -inf) and every range is ordered, so what the loop
  // computes from them is finite; the stage-2 D output no shorter than a
  // physics substep (at most one cycle starts per substep).
  void check_settings() const {
    const char* kS = "settings";
    for (const auto& [name, value] :
         {std::pair<const char*, double>{"ka", s_.ka}, {"kb", s_.kb}, {"kc", s_.kc},
          {"altitude", s_.altitude}, {"speed", s_.speed}, {"roll_rate", s_.roll_rate}})
      require_finite(value, kS, name);
    require(s_.blowup_speed > 0.0, "settings.blowup_speed must be a number > 0");
    require(s_.cull_step <= 0 || !std::isnan(s_.cull_threshold),
            "settings.cull_threshold must be a number");
    check_aero(s_.aero);
    if (path_) {
      for (const auto& [name, value] :
           {std::pair<const char*, double>{"k1", s_.k1}, {"k2", s_.k2}, {"k3", s_.k3},
            {"penalty_heading", s_.penalty_heading}, {"penalty_blowup", s_.penalty_blowup},
            {"check_time", s_.check_time}, {"reach_distance", s_.reach_distance}})
        require_finite(value, kS, name);
    }
    if (brain_) {
      for (const auto& [name, value] :
           {std::pair<const char*, double>{"cycle_min", s_.cycle_min},
            {"cycle_max", s_.cycle_max}, {"tail_bend_min", s_.tail_bend_min},
            {"tail_bend_max", s_.tail_bend_max}, {"tail_twist_max", s_.tail_twist_max},
            {"tail_spread_min", s_.tail_spread_min}, {"tail_spread_max", s_.tail_spread_max},
            {"position_scale", s_.position_scale}, {"velocity_scale", s_.velocity_scale},
            {"gyro_scale", s_.gyro_scale}})
        require_finite(value, kS, name);
      require(s_.cycle_min >= m_->opt.timestep && s_.cycle_min <= s_.cycle_max,
              "settings: cycle_min must be at least one physics substep and <= cycle_max");
      require(s_.tail_bend_min <= s_.tail_bend_max && s_.tail_spread_min <= s_.tail_spread_max,
              "settings: tail_bend_min <= tail_bend_max and tail_spread_min <= tail_spread_max");
    }
  }

  // Start state, the first target point, recording row 0.
  void start() {
    set_start_state(m_, d_, s_);
    mj_forward(m_, d_);
    targets_.assign(nu_, 0.0);
    servo_.assign(nu_, ServoStep());
    for (int j = 0; j < nu_; ++j) {
      const int i = c_.actuators[j].dofadr;
      servo_[j].m_adr = m_->M_rowadr[i] + m_->M_rownnz[i] - 1;  // diagonal of d->M
      servo_[j].kv_step = -m_->actuator_biasprm[j * mjNBIAS + 2];
    }
    tail_pose_ = c_.tail_pose;
    held_.assign(2 * nu_, 0.0);
    cycle_ = c_.cycle;
    if (brain_) {
      in_.assign(brain_->n_in, 0.0);
      hidden_.assign(brain_->n_hidden, 0.0);
      out_.assign(brain_->n_out, 0.0);
    }
    b_ = c_.fuselage.body;
    speed_now_ = s_.speed;
    if (path_) {
      closest_ = closest_point(*path_, d_->xipos + 3 * b_, 0);
      target_ = target_point(*path_, closest_, speed_now_);
    }
    if (s_.record) {
      Recording& rec = result_.recording;
      rec.nq = m_->nq, rec.nv = m_->nv, rec.nu = nu_, rec.n_out = brain_ ? brain_->n_out : 0;
      record();
    }
    z0_ = d_->qpos[2];
    for (int i = 0; i < 3; ++i) pos_[i] = d_->qpos[i];
    point_velocity(m_, d_, b_, d_->xipos + 3 * b_, v_prev_);
  }

  // Network inputs from the state at the start of this control step.
  void network_inputs() {
    const NetLayout& L = brain_->layout;
    const double* mat = d_->xmat + 9 * b_;
    const double* x = d_->xipos + 3 * b_;
    const double rel[3] = {target_[0] - x[0], target_[1] - x[1], target_[2] - x[2]};
    double* in = in_.data();
    to_body(mat, rel, in + L.in_target);
    to_body(mat, v_prev_, in + L.in_velocity);
    if (s_.gyro_gravity) {
      const double down[3] = {0.0, 0.0, -1.0};
      to_body(mat, down, in + L.in_gyro);
    } else {
      to_body(mat, d_->cvel + 6 * b_, in + L.in_gyro);
    }
    for (int i = 0; i < 3; ++i) {
      in[L.in_target + i] *= s_.position_scale;
      in[L.in_velocity + i] *= s_.velocity_scale;
      in[L.in_gyro + i] *= s_.gyro_scale;
    }
    for (int i = 0; i < L.n_previous; ++i) in[L.in_previous + i] = out_[i];
    in[L.in_bias] = 1.0;
  }

  // The network's step: its outputs, and the tail pose, which acts every
  // control step (wing scaling, phase and D wait for the next cycle). False,
  // a blow-up, when an output is NaN (weights so large that a sum reached
  // inf - inf): it would reach the cycle, the phases and the tail.
  bool think() {
    network_inputs();
    brain_->forward(in_.data(), hidden_.data(), out_.data());
    if (!all_finite(out_)) {
      end_ = EndReason::kBlowup;
      return false;
    }
    const double* o = out_.data() + brain_->layout.out_tail;
    tail_pose_.bend = std::clamp(c_.tail_pose.bend + o[0] * s_.tail_bend_max, s_.tail_bend_min,
                                 s_.tail_bend_max);
    tail_pose_.twist = o[1] * s_.tail_twist_max;
    tail_pose_.spread = std::clamp(
        c_.tail_pose.spread + o[2] * 0.5 * (s_.tail_spread_max - s_.tail_spread_min),
        s_.tail_spread_min, s_.tail_spread_max);
    return true;
  }

  // A controller cycle starts: hold the network's latest scaling, phase and
  // duration for it (stage 1: s = p = 0 and the genome's D throughout).
  void sample_cycle() {
    if (!brain_) return;
    const NetLayout& L = brain_->layout;
    for (int i = 0; i < 2 * nu_; ++i) held_[i] = out_[L.out_wing + i];
    cycle_ = std::clamp(c_.cycle + out_[L.out_cycle] * 0.5 * (s_.cycle_max - s_.cycle_min),
                        s_.cycle_min, s_.cycle_max);
  }

  // Joint targets of the periodic controllers (eq. 1, phase-warped in stage 2)
  // and the servo controls, with the torque limit inside the control law.
  void servo_controls() {
    const double tau_cycle = time_ - cycle_start_;
    const double dt = m_->opt.timestep;
    // every controller shares the cycle and the number of control points:
    // find the cycle point once, per servo only where a phase warps time
    const bool fourier = c_.fourier_controller;
    const CyclePoint shared = fourier ? CyclePoint{} : cycle_point(n_points_, cycle_, tau_cycle);
    const FourierPoint shared_f = fourier ? fourier_point(n_points_, cycle_, tau_cycle)
                                          : FourierPoint{};
    for (int j = 0; j < nu_; ++j) {
      const Actuator& a = c_.actuators[j];
      const double q = d_->qpos[a.qposadr], qd = d_->qvel[a.dofadr];
      const double scale = held_[2 * j], phase = held_[2 * j + 1];
      double u;
      if (fourier) {
        u = fourier_at(a.fourier.data(), phase == 0.0 ? shared_f
            : fourier_point(n_points_, cycle_, time_warp(tau_cycle, phase, cycle_)));
      } else {
        const CyclePoint at = phase == 0.0 ? shared
            : cycle_point(n_points_, cycle_, time_warp(tau_cycle, phase, cycle_));
        u = controller_at(a.points.data(), n_points_, at);
      }
      targets_[j] = (1.0 + scale) * a.amplitude * u;
      // the PD law at the step's end, q' = q + dt q̇' (docs/model.md,
      // "Servos"), is law - slope * (q̇' - q̇)
      ServoStep& sv = servo_[j];
      sv.qd = qd;
      sv.law = a.kp * (targets_[j] - q - dt * qd) - a.kv * qd;
      sv.slope = a.kv + dt * a.kp;
      sv.command = std::clamp(sv.law, -a.tau_max, a.tau_max);
      // move the target so MuJoCo's position servo (damping kv_step) yields
      // exactly the clipped torque
      d_->ctrl[j] = q + (sv.command + sv.kv_step * qd) / a.kp;
    }
  }

  // After the physics step: each servo's torque and the positive work it did
  // (docs/model.md, "Servo power"). MuJoCo's implicitfast step damps each
  // servo with its velocity gain kv_step, the law's slope (develop.py sets
  // it), and so solves the law at the step's end for a servo inside its
  // torque limit. A clamped servo's torque is τmax whatever its speed, but
  // the step damped it all the same: an extra inertia dt·slope, 2.2× the
  // servo's own at 0.005 s, that robbed saturated strokes of their torque
  // and made power and flight change with the substep. Where a servo's law
  // is clamped at the start or the end of the step, one Newton step takes
  // that damping off (servo_newton_step).
  void servo_torques() {
    if (diverged(d_)) return;  // a blow-up: the flight ends on it
    const double dt = m_->opt.timestep;
    bool exact = true;
    for (int j = 0; j < nu_; ++j) {
      const Actuator& a = c_.actuators[j];
      ServoStep& sv = servo_[j];
      sv.dv = d_->qvel[a.dofadr] - sv.qd;
      const double law = sv.law - sv.slope * sv.dv;
      sv.torque = std::clamp(law, -a.tau_max, a.tau_max);
      sv.inside = law > -a.tau_max && law < a.tau_max;
      // the impulse of the clamped law at the end less what the step applied
      sv.residual = dt * (sv.torque - (sv.command - sv.kv_step * sv.dv));
      exact = exact && std::fabs(sv.residual) <= kResidual * dt * a.tau_max;
    }
    if (!exact) servo_newton_step(dt);
    // positive work per substep: the servo's torque, its law clamped at the
    // step's end, times the joint's velocity over the step (q' = q + dt q̇')
    for (int j = 0; j < nu_; ++j)
      power_sum_ += std::max(0.0, servo_[j].torque * d_->qvel[c_.actuators[j].dofadr]);
  }

  // The substep's velocity change Δv solves M Δv = dt (f + τ(Δv)), with f
  // the step's other forces (held, as the implicit step holds them) and τ
  // the laws clamped at the end: the minimum of a convex function whose
  // gradient is -r, the residual, which lives on the servos' dofs. One Newton
  // step from MuJoCo's Δv, with H = M + dt·slope on the servos inside their
  // limit and an exact line search, leaves a median 0 and a 90th percentile
  // of a third of r (docs/model.md, "Servos"). The step reuses the two
  // factorizations MuJoCo made for this substep: d->qLD of M (mj_step1) and
  // d->qH of M + dt·slope on every servo (the implicitfast step), both of the
  // start state. H differs from one of them by dt·slope on a few servo dofs,
  // the clamped or the inside ones, whichever are fewer; below kLowRank of
  // them H⁻¹r is that factor's solve corrected by the Woodbury identity
  // (newton_direction), otherwise H is factored anew in d->qLD, which the
  // next mj_step1 makes anew.
  void servo_newton_step(double dt) {
    const int nv = m_->nv;
    rhs_.assign(nv, 0.0);
    direction_.resize(nv);
    int clamped = 0;
    for (int j = 0; j < nu_; ++j) {
      const ServoStep& sv = servo_[j];
      clamped += !sv.inside;
      rhs_[c_.actuators[j].dofadr] = sv.residual;
    }
    const bool from_qh = clamped <= nu_ - clamped;  // H = qH less the clamped
    low_rank_.clear();
    for (int j = 0; j < nu_; ++j)
      if (servo_[j].inside != from_qh) low_rank_.push_back(j);
    if (static_cast<int>(low_rank_.size()) <= kLowRank) {
      newton_direction(dt, from_qh);
    } else {
      for (int j = 0; j < nu_; ++j) {
        ServoStep& sv = servo_[j];
        sv.m_diag = d_->M[sv.m_adr];
        if (sv.inside) d_->M[sv.m_adr] = sv.m_diag + dt * sv.slope;
      }
      mj_factorM(m_, d_);
      mj_solveM(m_, d_, direction_.data(), rhs_.data(), 1);
      for (int j = 0; j < nu_; ++j) d_->M[servo_[j].m_adr] = servo_[j].m_diag;
    }
    const double alpha = line_search(dt);
    for (int j = 0; j < nu_; ++j) {
      const Actuator& a = c_.actuators[j];
      ServoStep& sv = servo_[j];
      const double x = alpha * direction_[a.dofadr];
      sv.dv += x;
      sv.torque = std::clamp(sv.law - sv.slope * sv.dv, -a.tau_max, a.tau_max);
    }
    for (int i = 0; i < nv; ++i) direction_[i] *= alpha;
    for (int i = 0; i < nv; ++i) d_->qvel[i] += direction_[i];
    mj_integratePos(m_, d_->qpos, direction_.data(), dt);
  }

  // H⁻¹r into direction_, with H = B + σ U K Uᵀ: B is qH (σ = -1, U the
  // clamped servos' dofs) or M (σ = +1, U the inside ones), K = dt·slope on
  // them. Woodbury: H⁻¹r = y - σ Z (K⁻¹ + σ Uᵀ Z)⁻¹ Uᵀ y, y = B⁻¹r, Z = B⁻¹U;
  // the k×k capacitance is positive definite either way (H is).
  void newton_direction(double dt, bool from_qh) {
    const int nv = m_->nv, k = static_cast<int>(low_rank_.size());
    const double sigma = from_qh ? -1.0 : 1.0;
    solves_.assign(static_cast<size_t>(k + 1) * nv, 0.0);  // r, then U's columns
    std::copy(rhs_.begin(), rhs_.end(), solves_.begin());
    for (int i = 0; i < k; ++i) solves_[(i + 1) * nv + c_.actuators[low_rank_[i]].dofadr] = 1.0;
    if (from_qh) {  // mj_solveM solves with d->qLD: lend it qH's factor
      std::swap(d_->qLD, d_->qH);
      std::swap(d_->qLDiagInv, d_->qHDiagInv);
    }
    mj_solveM(m_, d_, solves_.data(), solves_.data(), k + 1);
    if (from_qh) {
      std::swap(d_->qLD, d_->qH);
      std::swap(d_->qLDiagInv, d_->qHDiagInv);
    }
    const double* y = solves_.data();
    std::copy(y, y + nv, direction_.begin());
    if (k == 0) return;
    capacitance_.assign(static_cast<size_t>(k) * k, 0.0);
    small_.resize(k);
    for (int a = 0; a < k; ++a) {
      const int dof_a = c_.actuators[low_rank_[a]].dofadr;
      for (int b = 0; b < k; ++b)  // (Uᵀ Z)_ab = Z_b at dof a
        capacitance_[a * k + b] = sigma * solves_[(b + 1) * nv + dof_a];
      capacitance_[a * k + a] += 1.0 / (dt * servo_[low_rank_[a]].slope);
      small_[a] = y[dof_a];
    }
    mju_cholFactor(capacitance_.data(), k, 0.0);
    mju_cholSolve(small_.data(), capacitance_.data(), small_.data(), k);
    for (int b = 0; b < k; ++b) {
      const double w = sigma * small_[b];
      const double* z = solves_.data() + static_cast<size_t>(b + 1) * nv;
      for (int i = 0; i < nv; ++i) direction_[i] -= w * z[i];
    }
  }

  // The step length α along the Newton direction p that minimises the convex
  // function: its slope in α, g(α) = -p·r(Δv + αp), rises linearly between
  // kinks, where a servo's law crosses a limit and its term dt·slope·p² in
  // g' switches on or off; g(0) = -p·r < 0, so the root is found kink by kink.
  double line_search(double dt) {
    double g = 0.0, rise = 0.0;  // g(0), and g' just after 0
    kinks_.clear();
    for (int j = 0; j < nu_; ++j) {
      const Actuator& a = c_.actuators[j];
      const ServoStep& sv = servo_[j];
      const double p = direction_[a.dofadr];
      const double term = dt * sv.slope * p * p;
      g -= p * sv.residual;
      if (sv.inside) rise -= term;  // -p·K p (p·r = p·M p + p·K p)
      if (p == 0.0) continue;
      // the law along the step, law - slope·p·α, crosses ±τmax at these α
      const double law = sv.law - sv.slope * sv.dv, speed = sv.slope * p;
      const double to_upper = (law - a.tau_max) / speed, to_lower = (law + a.tau_max) / speed;
      const double enter = std::min(to_upper, to_lower), leave = std::max(to_upper, to_lower);
      if (leave <= 0.0) continue;     // moving away from the band: clamped all along
      if (enter > 0.0) kinks_.push_back({enter, term});  // reaches the band
      else rise += term;              // inside from the start
      kinks_.push_back({leave, -term});  // leaves it
    }
    rise -= g;  // + p·r
    if (!(g < 0.0)) return 0.0;  // no descent left (round-off)
    std::sort(kinks_.begin(), kinks_.end());
    double at = 0.0;
    for (const auto& [alpha, change] : kinks_) {
      const double next = g + rise * (alpha - at);
      if (next >= 0.0) break;
      g = next, at = alpha, rise += change;
    }
    return at - g / rise;  // rise = p·M p + terms inside > 0
  }

  // The physics substeps of one control step: controllers, servos, aero,
  // mj_step2. False, a blow-up, when a control or force is not finite or the
  // state diverged.
  bool fly_substeps() {
    for (int k = 0; k < s_.substeps; ++k) {
      // a controller cycle starts (the first at t = 0): sample scaling, phase
      // and duration from the network's latest outputs and hold them
      if (step_ == 0 && k == 0) sample_cycle();
      while (time_ >= cycle_start_ + cycle_) {
        cycle_start_ += cycle_;
        sample_cycle();
      }
      if (!step1_done_) mj_step1(m_, d_);
      step1_done_ = false;
      servo_controls();
      if (s_.aero.enabled) {
        apply_aero(m_, d_, s_.aero, c_.films, c_.tail, tail_pose_, c_.fuselage, c_.spars,
                   &aero_scratch_);
      }
      // nothing that is not finite goes into MuJoCo (a force that overflowed)
      if (!all_finite(d_->ctrl, nu_) ||
          (s_.aero.enabled && !all_finite(d_->xfrc_applied, 6 * m_->nbody))) {
        end_ = EndReason::kBlowup;
        return false;
      }
      if (inputs_) {  // the benchmark replays these through bare mj_step
        inputs_->insert(inputs_->end(), d_->ctrl, d_->ctrl + m_->nu);
        inputs_->insert(inputs_->end(), d_->xfrc_applied, d_->xfrc_applied + 6 * m_->nbody);
      }
      mj_step2(m_, d_);
      servo_torques();
      time_ = (static_cast<double>(step_) * s_.substeps + k + 1) * m_->opt.timestep;
      ++substeps_done_;
      if (diverged(d_)) {
        end_ = EndReason::kBlowup;
        return false;
      }
    }
    return true;
  }

  // Positions and velocities of the new state, for the checks and fitness:
  // the next substep's mj_step1, done now (it depends on neither ctrl nor
  // xfrc_applied, so the flight is the same bit for bit). False on a blow-up.
  bool measure() {
    mj_step1(m_, d_);
    step1_done_ = true;
    if (diverged(d_) ||  // mj_step1 checks positions and velocities
        max_body_speed(m_, d_) > s_.blowup_speed) {
      end_ = EndReason::kBlowup;
      return false;
    }
    return true;
  }

  // The fitness terms of this control step: eq. 11, and on a path eq. 12,
  // the distances, completion and the heading check.
  void score() {
    const double* x = d_->xipos + 3 * b_;
    for (int i = 0; i < 3; ++i) pos_[i] = d_->qpos[i];
    double v[3];
    point_velocity(m_, d_, b_, x, v);
    const double* w = d_->cvel + 6 * b_;
    const double wn = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    integral_ += (s_.kb * v[0] - s_.kc * wn) * s_.control_dt;  // eq. 11, d_f = +x
    speed_now_ = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    speed_sum_ += speed_now_;
    if (path_) follow_path(x, v);
    for (int i = 0; i < 3; ++i) v_prev_[i] = v[i];
  }

  void follow_path(const double* x, const double* v) {
    closest_ = closest_point(*path_, x, closest_.segment);
    target_ = target_point(*path_, closest_, speed_now_);
    const Vec3 dir = path_->direction(closest_.segment);
    const double vt = v[0] * dir[0] + v[1] * dir[1] + v[2] * dir[2];
    double to_t[3] = {target_[0] - x[0], target_[1] - x[1], target_[2] - x[2]};
    const double tn = std::sqrt(to_t[0] * to_t[0] + to_t[1] * to_t[1] + to_t[2] * to_t[2]);
    double a_t = 0.0;
    if (tn > 1e-12) {
      for (int i = 0; i < 3; ++i) a_t += (v[i] - v_prev_[i]) / s_.control_dt * to_t[i] / tn;
    }
    // eq. 12: lower is better
    path_integral_ += (s_.k1 * closest_.distance - s_.k2 * vt - s_.k3 * a_t) * s_.control_dt;
    dist_sum_ += closest_.distance;
    dist_max_ = std::max(dist_max_, closest_.distance);
    // a path point is reached when passed close by, not when merely the
    // nearest to a creature flying elsewhere
    if (closest_.distance <= s_.reach_distance) reached_ = std::max(reached_, closest_.arc);
    const double* mat = d_->xmat + 9 * b_;
    const double heading = mat[0] * dir[0] + mat[3] * dir[1] + mat[6] * dir[2];
    if (time_ <= s_.check_time + 1e-12 && heading <= 0.0) heading_failure_ = true;
  }

  // One row of the recording: the state, and what acted on it.
  void record() {
    Recording& rec = result_.recording;
    rec.time.push_back(d_->time);
    rec.qpos.insert(rec.qpos.end(), d_->qpos, d_->qpos + m_->nq);
    rec.qvel.insert(rec.qvel.end(), d_->qvel, d_->qvel + m_->nv);
    rec.target.insert(rec.target.end(), targets_.begin(), targets_.end());
    rec.energy.push_back(d_->energy[0] + d_->energy[1]);
    rec.tail_pose.insert(rec.tail_pose.end(),
                         {tail_pose_.bend, tail_pose_.twist, tail_pose_.spread});
    if (path_) rec.path_target.insert(rec.path_target.end(), target_.begin(), target_.end());
    if (brain_) rec.outputs.insert(rec.outputs.end(), out_.begin(), out_.end());
  }

  // Early ends after a control step: ground, path done, heading failure
  // (when it aborts), the interim cull of stage 1.
  EndReason early_end() const {
    if (d_->xipos[3 * b_ + 2] <= 0.0) return EndReason::kGround;
    if (path_ && s_.end_at_path_end && path_->length() > 0.0 &&
        closest_.arc >= path_->length())
      return EndReason::kPathEnd;  // the closest point is the path's end: it is done
    if (heading_failure_ && s_.abort_on_heading_failure) return EndReason::kCulled;
    if (!path_ && step_ == s_.cull_step && s_.ka * time_ + integral_ < s_.cull_threshold)
      return EndReason::kCulled;
    return EndReason::kTimeout;
  }

  // eq. 11, the means, and on a path eq. 12-13 and its group.
  Result finish() {
    Result& r = result_;
    r.steps = step_;
    r.end_reason = end_;
    r.time_aloft = time_;
    // eq. 11; a blow-up keeps only its time aloft (no credit for exploding speed)
    r.fitness = s_.ka * time_ + (end_ == EndReason::kBlowup ? 0.0 : integral_);
    r.distance_forward = pos_[0];
    for (int i = 0; i < 3; ++i) r.final_position[i] = pos_[i];
    r.mean_speed = speed_sum_ / std::max(1, step_);
    const double t_sound = step_ * s_.control_dt;
    r.mean_sink_rate = t_sound > 0.0 ? (pos_[2] - z0_) / t_sound : 0.0;
    r.mean_power_per_kg = substeps_done_ > 0 ? power_sum_ / substeps_done_ / c_.mass : 0.0;
    if (!std::isfinite(r.mean_power_per_kg)) r.mean_power_per_kg = 0.0;
    if (path_) {
      r.heading_failure = heading_failure_;
      r.mean_path_distance = dist_sum_ / std::max(1, step_);
      r.max_path_distance = dist_max_;
      r.completion = path_->length() > 0.0 ? reached_ / path_->length() : 1.0;
      const double mean = t_sound > 0.0 ? path_integral_ / t_sound : 0.0;
      if (end_ == EndReason::kBlowup) {  // eq. 13
        r.group = Group::kBlowup;
        r.path_fitness = s_.penalty_blowup + mean;
      } else if (heading_failure_ || end_ == EndReason::kGround) {
        r.group = Group::kHeadingFailure;
        r.path_fitness = s_.penalty_heading + mean;
      } else {
        r.group = Group::kSurvivor;
        r.path_fitness = path_integral_;
      }
    }
    return std::move(result_);
  }

  // what flies
  const Creature& c_;
  const Brain* brain_;
  const Path* path_;
  const EpisodeSettings& s_;
  const mjModel* m_;
  std::vector<double>* inputs_;  // the benchmark's log of every substep's inputs, or null
  std::unique_ptr<mjData, DataDeleter> data_;
  mjData* d_ = nullptr;
  int nu_ = 0, n_points_ = 0, b_ = 0;  // actuators, control points, fuselage body
  Result result_;
  // controllers, servos, aero
  std::vector<double> targets_;
  // one servo in one substep: its law at the step's end, law - slope·(q̇' - q̇),
  // the command at the start, and after the step the torque of the clamped law
  struct ServoStep {
    double qd = 0.0, law = 0.0, slope = 0.0, command = 0.0;
    double dv = 0.0, torque = 0.0, residual = 0.0;
    bool inside = true;       // inside its torque limit at the step's end
    double kv_step = 0.0;     // MuJoCo's velocity gain of the servo
    int m_adr = 0;            // its diagonal in d->M
    double m_diag = 0.0;      // M's diagonal there, while H is factored
  };
  static constexpr double kResidual = 1e-10;  // no Newton step below this impulse, × dt·τmax
  std::vector<ServoStep> servo_;
  std::vector<double> rhs_, direction_;  // the Newton step, nv
  static constexpr int kLowRank = 6;     // most servos H may differ from a factor on
  std::vector<int> low_rank_;            // those servos
  std::vector<double> solves_, capacitance_, small_;  // Woodbury's
  std::vector<std::pair<double, double>> kinks_;      // α and the change of g' there
  AeroScratch aero_scratch_;
  TailPose tail_pose_;
  std::vector<double> in_, hidden_, out_;  // network buffers
  std::vector<double> held_;               // s, p per actuator, sampled per cycle
  double cycle_ = 0.0;                     // D held for the current cycle
  // the clock
  double time_ = 0.0;         // our own clock: MuJoCo resets d->time on divergence
  double cycle_start_ = 0.0;  // start of the current controller cycle
  int step_ = 0;
  long substeps_done_ = 0;
  bool step1_done_ = false;   // mj_step1 already run on the current state
  EndReason end_ = EndReason::kTimeout;
  // fitness
  double z0_ = 0.0;
  double pos_[3] = {0.0, 0.0, 0.0};  // last sound body position
  double v_prev_[3] = {0.0, 0.0, 0.0};
  double integral_ = 0.0;       // eq. 11 integral term
  double speed_now_ = 0.0, speed_sum_ = 0.0;
  double power_sum_ = 0.0;      // sum over substeps and servos of max(0, τ·q̇')
  // path
  ClosestPoint closest_;
  Vec3 target_{0.0, 0.0, 0.0};
  double path_integral_ = 0.0;  // eq. 12 integral
  double dist_sum_ = 0.0, dist_max_ = 0.0, reached_ = 0.0;
  bool heading_failure_ = false;
};

}  // namespace

Result run_episode(const Job& job, const EpisodeSettings& s) { return run_episode(job, s, nullptr); }

Result run_episode(const Job& job, const EpisodeSettings& s, std::vector<double>* inputs) {
  return Flight(job, s, inputs).run();
}

double bare_steps(const Creature& c, const EpisodeSettings& s, int n) {
  require(n >= 0 && s.substeps >= 1, "bare_steps: n must be >= 0 and substeps >= 1");
  ErrorGuard guard;
  const mjModel* m = c.model;
  // fly the real episode once, logging every substep's controls and forces ...
  EpisodeSettings logged = s;
  logged.steps = static_cast<int>((static_cast<long long>(n) + s.substeps - 1) / s.substeps);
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
    set_start_state(m, d, s);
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

std::vector<double> aero_wrench(const Creature& c, const double* qpos, const double* qvel,
                                const AeroParams& params, const TailPose& pose) {
  const mjModel* m = c.model;
  check_aero(params);
  require(all_finite(qpos, m->nq) && all_finite(qvel, m->nv) && std::isfinite(pose.bend) &&
              std::isfinite(pose.twist) && std::isfinite(pose.spread),
          "aero_wrench: qpos, qvel and the tail pose must be finite numbers");
  ErrorGuard guard;
  std::unique_ptr<mjData, DataDeleter> data(mj_makeData(m));
  if (!data) throw MujocoError("mj_makeData failed");
  mjData* d = data.get();
  mju_copy(d->qpos, qpos, m->nq);
  mju_copy(d->qvel, qvel, m->nv);
  mj_kinematics(m, d);
  mj_comPos(m, d);
  mj_comVel(m, d);
  AeroScratch scratch;
  apply_aero(m, d, params, c.films, c.tail, pose, c.fuselage, c.spars, &scratch);
  return std::vector<double>(d->xfrc_applied, d->xfrc_applied + 6 * m->nbody);
}

std::vector<double> film_exposure_at(const Creature& c, const double* qpos) {
  const mjModel* m = c.model;
  require(all_finite(qpos, m->nq), "film_exposure: qpos must be finite numbers");
  ErrorGuard guard;
  std::unique_ptr<mjData, DataDeleter> data(mj_makeData(m));
  if (!data) throw MujocoError("mj_makeData failed");
  mju_copy(data->qpos, qpos, m->nq);
  mj_kinematics(m, data.get());
  std::vector<double> exposed =
      film_exposure(data.get(), c.fuselage.body, c.film_triangles, c.film_subdivisions);
  if (exposed.size() != c.films.size())
    throw std::logic_error("film_exposure: one value per film patch expected");
  return exposed;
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
        // Q, or the worst finite value where Q itself is not a number
        results[i].path_fitness = std::isfinite(settings.penalty_blowup)
                                      ? settings.penalty_blowup
                                      : std::numeric_limits<double>::max();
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
