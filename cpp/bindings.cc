// nanobind module patagia._core: bindings only; docs and the user-facing checks
// live in Python. The core trusts no number it is handed: make_creature, the
// flight's check and Path::finalize refuse what would not be finite or in
// range (ValueError here), and the sizes of the arrays are checked below.
#include <cmath>
#include <cstdint>
#include <memory>
#include <vector>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "aero.h"
#include "control.h"
#include "episode.h"
#include "path.h"

namespace nb = nanobind;
using namespace nb::literals;

namespace patagia {
namespace {

using CArray = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;
using OutArray = nb::ndarray<nb::numpy, double>;

// A Creature plus a reference that keeps its Python-owned MjModel alive.
struct PyCreature {
  Creature creature;
  nb::object model_ref;
};

OutArray to_numpy(std::vector<double> values, std::vector<size_t> shape) {
  auto* owned = new std::vector<double>(std::move(values));
  nb::capsule owner(owned, [](void* p) noexcept { delete static_cast<std::vector<double>*>(p); });
  return OutArray(owned->data(), shape.size(), shape.data(), owner);
}

// A recording as a dict of numpy arrays, None when nothing was recorded. The
// arrays view one heap copy of the recording (no further copy), which they
// keep alive; they do not point into the Result.
nb::object recording_dict(Recording&& recording) {
  if (recording.time.empty()) return nb::none();
  auto* rec = new Recording(std::move(recording));
  nb::capsule owner(rec, [](void* p) noexcept { delete static_cast<Recording*>(p); });
  const size_t rows = rec->time.size();
  auto view = [&](std::vector<double>& v, std::initializer_list<size_t> shape) {
    return nb::cast(OutArray(v.data(), shape.size(), shape.begin(), owner));
  };
  nb::dict out;
  out["time"] = view(rec->time, {rows});
  out["qpos"] = view(rec->qpos, {rows, static_cast<size_t>(rec->nq)});
  out["qvel"] = view(rec->qvel, {rows, static_cast<size_t>(rec->nv)});
  out["target"] = view(rec->target, {rows, static_cast<size_t>(rec->nu)});
  out["energy"] = view(rec->energy, {rows});
  out["tail_pose"] = view(rec->tail_pose, {rows, 3});
  if (!rec->path_target.empty()) out["path_target"] = view(rec->path_target, {rows, 3});
  if (!rec->outputs.empty())
    out["outputs"] = view(rec->outputs, {rows, static_cast<size_t>(rec->n_out)});
  return out;
}

// An enum member's bound name ("timeout", ...), and back.
template <typename E>
nb::object enum_name(E value) {
  return nb::cast(value).attr("name");
}

template <typename E>
E enum_value(const std::string& name) {
  nb::object members = nb::type<E>().attr("__members__");
  nb::object member = members.attr("get")(name);
  if (member.is_none())
    throw nb::value_error(("unknown name '" + name + "' (expected one of " +
                           nb::cast<std::string>(nb::str(nb::tuple(members))) + ")").c_str());
  return nb::cast<E>(member);
}

std::vector<Result> py_run_batch(const std::vector<PyCreature*>& creatures,
                                 const EpisodeSettings& settings, int threads,
                                 const std::vector<const Brain*>& brains,
                                 const std::vector<const Path*>& paths) {
  if (!brains.empty() && brains.size() != creatures.size())
    throw nb::value_error("brains must be empty or one per creature");
  if (!paths.empty() && paths.size() != creatures.size())
    throw nb::value_error("paths must be empty or one per creature");
  std::vector<Job> jobs;
  for (size_t i = 0; i < creatures.size(); ++i) {
    if (!creatures[i]) throw nb::value_error("creature is None");
    Job job;
    job.creature = &creatures[i]->creature;
    if (!brains.empty()) job.brain = brains[i];
    if (!paths.empty()) job.path = paths[i];
    jobs.push_back(job);
  }
  nb::gil_scoped_release release;
  return run_batch(jobs, settings, threads);
}

OutArray py_aero_wrench(const PyCreature& py, CArray qpos, CArray qvel,
                        const AeroParams& params, double tail_bend, double tail_twist,
                        double tail_spread) {
  const mjModel* m = py.creature.model;
  if (qpos.size() != static_cast<size_t>(m->nq) || qvel.size() != static_cast<size_t>(m->nv))
    throw nb::value_error("qpos/qvel sizes do not match the model");
  return to_numpy(aero_wrench(py.creature, qpos.data(), qvel.data(), params,
                              {tail_bend, tail_twist, tail_spread}),
                  {static_cast<size_t>(m->nbody), 6});
}

// A position for the path queries: 3 finite values within the path's own
// coordinate bound (a flight's positions always are).
void check_position(const CArray& pos) {
  if (pos.size() != 3) throw nb::value_error("position must have 3 values");
  for (size_t i = 0; i < 3; ++i)
    if (!(std::fabs(pos.data()[i]) <= kMaxCoordinate))
      throw nb::value_error("position must be finite numbers within +-1e100 m");
}

nb::dict patches_dict(const std::vector<Patch>& patches) {
  std::vector<double> centers, normals, areas, exposed, bodies;
  for (const Patch& p : patches) {
    centers.insert(centers.end(), p.center.begin(), p.center.end());
    normals.insert(normals.end(), p.normal.begin(), p.normal.end());
    areas.push_back(p.area);
    exposed.push_back(p.exposed);
    bodies.push_back(p.body);
  }
  const size_t n = patches.size();
  nb::dict out;
  out["center"] = to_numpy(centers, {n, 3});
  out["normal"] = to_numpy(normals, {n, 3});
  out["area"] = to_numpy(areas, {n});
  out["exposed"] = to_numpy(exposed, {n});
  out["body"] = to_numpy(bodies, {n});
  return out;
}

}  // namespace
}  // namespace patagia

NB_MODULE(_core, m) {
  using namespace patagia;
  m.doc() = "patagia C++ core: aerodynamics, controllers and the episode loop on MuJoCo";

  nb::class_<AeroParams>(m, "AeroParams")
      .def(nb::init<>())
      .def_rw("enabled", &AeroParams::enabled)
      .def_rw("rho", &AeroParams::rho)
      .def_rw("cl0", &AeroParams::cl0)
      .def_rw("cl_slope", &AeroParams::cl_slope)
      .def_rw("alpha_stall", &AeroParams::alpha_stall)
      .def_rw("stall_sharpness", &AeroParams::stall_sharpness)
      .def_rw("cd0", &AeroParams::cd0)
      .def_rw("induced", &AeroParams::induced)
      .def_rw("cd_max", &AeroParams::cd_max)
      .def_rw("body_cd", &AeroParams::body_cd);

  nb::class_<EpisodeSettings>(m, "EpisodeSettings")
      .def(nb::init<>())
      .def_rw("control_dt", &EpisodeSettings::control_dt)
      .def_rw("substeps", &EpisodeSettings::substeps)
      .def_rw("steps", &EpisodeSettings::steps)
      .def_rw("ka", &EpisodeSettings::ka)
      .def_rw("kb", &EpisodeSettings::kb)
      .def_rw("kc", &EpisodeSettings::kc)
      .def_rw("altitude", &EpisodeSettings::altitude)
      .def_rw("speed", &EpisodeSettings::speed)
      .def_rw("roll_rate", &EpisodeSettings::roll_rate)
      .def_rw("blowup_speed", &EpisodeSettings::blowup_speed)
      .def_rw("cull_step", &EpisodeSettings::cull_step)
      .def_rw("cull_threshold", &EpisodeSettings::cull_threshold)
      .def_rw("record", &EpisodeSettings::record)
      .def_rw("aero", &EpisodeSettings::aero)
      .def_rw("k1", &EpisodeSettings::k1)
      .def_rw("k2", &EpisodeSettings::k2)
      .def_rw("k3", &EpisodeSettings::k3)
      .def_rw("penalty_heading", &EpisodeSettings::penalty_heading)
      .def_rw("penalty_blowup", &EpisodeSettings::penalty_blowup)
      .def_rw("check_time", &EpisodeSettings::check_time)
      .def_rw("reach_distance", &EpisodeSettings::reach_distance)
      .def_rw("abort_on_heading_failure", &EpisodeSettings::abort_on_heading_failure)
      .def_rw("end_at_path_end", &EpisodeSettings::end_at_path_end)
      .def_rw("cycle_min", &EpisodeSettings::cycle_min)
      .def_rw("cycle_max", &EpisodeSettings::cycle_max)
      .def_rw("tail_bend_min", &EpisodeSettings::tail_bend_min)
      .def_rw("tail_bend_max", &EpisodeSettings::tail_bend_max)
      .def_rw("tail_twist_max", &EpisodeSettings::tail_twist_max)
      .def_rw("tail_spread_min", &EpisodeSettings::tail_spread_min)
      .def_rw("tail_spread_max", &EpisodeSettings::tail_spread_max)
      .def_rw("position_scale", &EpisodeSettings::position_scale)
      .def_rw("velocity_scale", &EpisodeSettings::velocity_scale)
      .def_rw("gyro_scale", &EpisodeSettings::gyro_scale)
      .def_rw("gyro_gravity", &EpisodeSettings::gyro_gravity);

  // the names of the end reasons and groups, stated once (Python reads them here)
  nb::enum_<EndReason>(m, "EndReason")
      .value("timeout", EndReason::kTimeout)
      .value("ground", EndReason::kGround)
      .value("blowup", EndReason::kBlowup)
      .value("culled", EndReason::kCulled)
      .value("path_end", EndReason::kPathEnd);
  nb::enum_<Group>(m, "Group")
      .value("survivor", Group::kSurvivor)
      .value("heading_failure", Group::kHeadingFailure)
      .value("blowup", Group::kBlowup);

  nb::class_<Result>(m, "Result")
      .def(nb::init<>())
      .def(nb::init<const Result&>(), "other"_a)
      .def_rw("fitness", &Result::fitness)
      .def_rw("time_aloft", &Result::time_aloft)
      .def_prop_rw("end_reason", [](const Result& r) { return enum_name(r.end_reason); },
                   [](Result& r, const std::string& name) {
                     r.end_reason = enum_value<EndReason>(name);
                   })
      .def_rw("distance_forward", &Result::distance_forward)
      .def_rw("mean_speed", &Result::mean_speed)
      .def_rw("mean_sink_rate", &Result::mean_sink_rate)
      .def_rw("mean_power_per_kg", &Result::mean_power_per_kg)
      .def_rw("final_position", &Result::final_position)
      .def_rw("steps", &Result::steps)
      .def_rw("error", &Result::error)
      .def_prop_ro("recording",
                   [](const Result& r) { return recording_dict(Recording(r.recording)); },
                   "The recording as a dict of arrays (a copy), or None.")
      .def("take_recording",
           [](Result& r) {
             Recording taken = std::move(r.recording);
             r.recording = Recording();
             return recording_dict(std::move(taken));
           },
           "The recording as a dict of arrays, moved out of this Result (no copy), or None.")
      .def_rw("path_fitness", &Result::path_fitness)
      .def_prop_rw("group", [](const Result& r) { return enum_name(r.group); },
                   [](Result& r, const std::string& name) { r.group = enum_value<Group>(name); })
      .def_rw("heading_failure", &Result::heading_failure)
      .def_rw("mean_path_distance", &Result::mean_path_distance)
      .def_rw("max_path_distance", &Result::max_path_distance)
      .def_rw("completion", &Result::completion);

  nb::class_<CreatureSpec>(m, "CreatureSpec")
      .def(nb::init<>())
      .def_rw("fuselage_body", &CreatureSpec::fuselage_body)
      .def_rw("fuselage_radius", &CreatureSpec::fuselage_radius)
      .def_rw("fuselage_length", &CreatureSpec::fuselage_length)
      .def_rw("tail_radius", &CreatureSpec::tail_radius)
      .def_rw("tail_vertex", &CreatureSpec::tail_vertex)
      .def_rw("tail_bend", &CreatureSpec::tail_bend)
      .def_rw("tail_twist", &CreatureSpec::tail_twist)
      .def_rw("tail_spread", &CreatureSpec::tail_spread)
      .def_rw("film_vertices", &CreatureSpec::film_vertices)
      .def_rw("film_body", &CreatureSpec::film_body)
      .def_rw("film_subdivisions", &CreatureSpec::film_subdivisions)
      .def_rw("film_shielding", &CreatureSpec::film_shielding)
      .def_rw("spar_body", &CreatureSpec::spar_body)
      .def_rw("spar_radius", &CreatureSpec::spar_radius)
      .def_rw("spar_length", &CreatureSpec::spar_length)
      .def_rw("act_qposadr", &CreatureSpec::act_qposadr)
      .def_rw("act_dofadr", &CreatureSpec::act_dofadr)
      .def_rw("act_amplitude", &CreatureSpec::act_amplitude)
      .def_rw("act_kp", &CreatureSpec::act_kp)
      .def_rw("act_kv", &CreatureSpec::act_kv)
      .def_rw("act_tau_max", &CreatureSpec::act_tau_max)
      .def_rw("act_points", &CreatureSpec::act_points)
      .def_rw("fourier_controller", &CreatureSpec::fourier_controller)
      .def_rw("cycle", &CreatureSpec::cycle)
      .def_rw("mass", &CreatureSpec::mass);

  nb::class_<PyCreature>(m, "Creature")
      .def("__init__",
           [](PyCreature* self, nb::object model, const CreatureSpec& spec) {
             const auto address = nb::cast<uintptr_t>(model.attr("_address"));
             new (self) PyCreature{make_creature(reinterpret_cast<const mjModel*>(address), spec),
                                   model};
           },
           "model"_a, "spec"_a, "The creature of `spec` on `model` (a mujoco.MjModel, kept alive).")
      .def_prop_ro("film_patches",
                   [](const PyCreature& c) { return patches_dict(c.creature.films); })
      .def("tail_patches",
           [](const PyCreature& c, double bend, double twist, double spread) {
             std::vector<Patch> out;
             tail_patches(c.creature.tail, {bend, twist, spread}, c.creature.fuselage.body,
                          &out);
             return patches_dict(out);
           },
           "bend"_a, "twist"_a, "spread"_a)
      .def(
          "film_exposure",
          [](const PyCreature& c, CArray qpos) {
            if (qpos.size() != static_cast<size_t>(c.creature.model->nq))
              throw nb::value_error("qpos size does not match the model");
            std::vector<double> out = film_exposure_at(c.creature, qpos.data());
            const size_t n = out.size();
            return to_numpy(out, {n});
          },
          "qpos"_a,
          "The exposed fraction of each film patch at pose `qpos` (film shielding, "
          "docs/model.md), whether or not this creature's forces use it.");

  nb::class_<NetLayout>(m, "NetLayout")
      .def(nb::init<>())
      .def_rw("n_wing", &NetLayout::n_wing)
      .def_rw("in_target", &NetLayout::in_target)
      .def_rw("in_velocity", &NetLayout::in_velocity)
      .def_rw("in_gyro", &NetLayout::in_gyro)
      .def_rw("in_previous", &NetLayout::in_previous)
      .def_rw("n_previous", &NetLayout::n_previous)
      .def_rw("in_bias", &NetLayout::in_bias)
      .def_rw("out_wing", &NetLayout::out_wing)
      .def_rw("out_tail", &NetLayout::out_tail)
      .def_rw("out_cycle", &NetLayout::out_cycle);

  nb::class_<Brain>(m, "Brain")
      .def("__init__",
           [](Brain* self, int n_in, int n_hidden, int n_out, CArray w1, CArray w2,
              const NetLayout& layout) {
             if (n_in < 1 || n_hidden < 1 || n_out < 1)
               throw nb::value_error("brain sizes must be positive");
             if (w1.size() != static_cast<size_t>(n_in) * n_hidden ||
                 w2.size() != static_cast<size_t>(n_out) * n_hidden)
               throw nb::value_error("w1 must be (n_hidden, n_in) and w2 (n_out, n_hidden)");
             auto finite = [](const CArray& a) {
               for (size_t i = 0; i < a.size(); ++i)
                 if (!std::isfinite(a.data()[i])) return false;
               return true;
             };
             if (!finite(w1) || !finite(w2)) throw nb::value_error("brain weights must be finite");
             new (self) Brain();
             self->n_in = n_in, self->n_hidden = n_hidden, self->n_out = n_out;
             self->w1.assign(w1.data(), w1.data() + w1.size());
             self->w2.assign(w2.data(), w2.data() + w2.size());
             self->layout = layout;
           },
           "n_in"_a, "n_hidden"_a, "n_out"_a, "w1"_a, "w2"_a, "layout"_a = NetLayout())
      .def_ro("n_in", &Brain::n_in)
      .def_ro("n_hidden", &Brain::n_hidden)
      .def_ro("n_out", &Brain::n_out)
      .def_ro("layout", &Brain::layout)
      .def("forward",
           [](const Brain& b, CArray in) {
             if (in.size() != static_cast<size_t>(b.n_in)) throw nb::value_error("bad input size");
             std::vector<double> hidden(b.n_hidden), out(b.n_out);
             b.forward(in.data(), hidden.data(), out.data());
             return to_numpy(out, {out.size()});
           },
           "inputs"_a);

  nb::class_<Path>(m, "Path")
      .def("__init__",
           [](Path* self, CArray points, int lookahead, double target_time, double target_min) {
             if (points.ndim() != 2 || points.shape(1) != 3 || points.shape(0) < 2)
               throw nb::value_error("points must be (n >= 2, 3)");
             new (self) Path();
             for (size_t i = 0; i < points.shape(0); ++i)
               self->points.push_back({points.data()[3 * i], points.data()[3 * i + 1],
                                       points.data()[3 * i + 2]});
             self->lookahead = lookahead;
             self->target_time = target_time;
             self->target_min = target_min;
             self->finalize();
           },
           "points"_a, "lookahead"_a, "target_time"_a, "target_min"_a)
      .def_prop_ro("length", &Path::length)
      .def("at", [](const Path& p, double s) { Vec3 v = p.at(s); return nb::make_tuple(v[0], v[1], v[2]); })
      .def("closest_point",
           [](const Path& p, CArray pos, int from) {
             check_position(pos);
             ClosestPoint c = closest_point(p, pos.data(), from);
             return nb::make_tuple(c.segment, c.arc, c.distance,
                                   nb::make_tuple(c.point[0], c.point[1], c.point[2]));
           },
           "position"_a, "segment"_a = 0,
           "(segment, arc length s*, distance, point) of the closest point, searched from `segment`")
      .def("target_point",
           [](const Path& p, CArray pos, int from, double speed) {
             check_position(pos);
             ClosestPoint c = closest_point(p, pos.data(), from);
             Vec3 t = target_point(p, c, speed);
             return nb::make_tuple(t[0], t[1], t[2]);
           },
           "position"_a, "segment"_a, "speed"_a);

  m.def("run_batch", &py_run_batch, "creatures"_a, "settings"_a, "threads"_a = 1,
        "brains"_a = std::vector<const Brain*>(), "paths"_a = std::vector<const Path*>(),
        "Fly every creature (with its brain and path, if given); one Result each, in order.");
  m.def("bare_steps",
        [](const PyCreature& c, const EpisodeSettings& s, int n) {
          nb::gil_scoped_release release;
          return bare_steps(c.creature, s, n);
        },
        "creature"_a, "settings"_a, "n"_a,
        "Seconds for n bare mj_step calls replaying the creature's own episode (controls, forces).");
  m.def("time_warp", &time_warp, "tau"_a, "phase"_a, "cycle"_a,
        "Phase transformation t' of one cycle (Fig. 14).");
  m.def("aero_wrench", &py_aero_wrench, "creature"_a, "qpos"_a, "qvel"_a, "aero"_a,
        "tail_bend"_a, "tail_twist"_a, "tail_spread"_a,
        "Aerodynamic force and torque on every body, (nbody, 6), about each body's COM.");
  m.def("coefficients",
        [](const AeroParams& p, double alpha) {
          double cl, cd;
          coefficients(p, alpha, &cl, &cd);
          return nb::make_tuple(cl, cd);
        },
        "aero"_a, "alpha"_a, "Lift and drag coefficients at angle of attack alpha (rad).");
  m.def("patch_force",
        [](const AeroParams& p, double area, CArray normal, CArray forward, CArray vel) {
          if (normal.size() != 3 || forward.size() != 3 || vel.size() != 3)
            throw nb::value_error("normal, forward and velocity must have 3 values each");
          double f[3];
          const double alpha = patch_force(p, area, normal.data(), forward.data(),
                                           vel.data(), f);
          return nb::make_tuple(nb::make_tuple(f[0], f[1], f[2]), alpha);
        },
        "aero"_a, "area"_a, "normal"_a, "forward"_a, "velocity"_a,
        "eqs. 2-3 on one patch: returns ((fx, fy, fz), alpha).");
  m.def("controller",
        [](CArray points, double cycle, double t) {
          return controller(points.data(), static_cast<int>(points.size()), cycle, t);
        },
        "points"_a, "cycle"_a, "t"_a, "eq. 1: the periodic controller U(t).");
  m.def("fourier_controller",
        [](CArray points, double cycle, double t) {
          if (points.size() > static_cast<size_t>(kMaxFourierPoints))
            throw nb::value_error("a Fourier controller takes at most 32 control points");
          return fourier_controller(points.data(), static_cast<int>(points.size()), cycle, t);
        },
        "points"_a, "cycle"_a, "t"_a,
        "sim.controller = 'fourier': the trigonometric interpolant of the points, U(t).");
}
