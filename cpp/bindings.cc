// nanobind module patagia._core: bindings only; checks and docs live in Python.
#include <cstdint>
#include <memory>
#include <vector>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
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
using IArray = nb::ndarray<const int32_t, nb::c_contig, nb::device::cpu>;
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

Vec3 vec3(const CArray& a) {
  if (a.size() != 3) throw nb::value_error("expected 3 values");
  return {a.data()[0], a.data()[1], a.data()[2]};
}

PyCreature make_creature(nb::object model, uintptr_t model_address, int fuselage_body,
                         double fuselage_radius, double fuselage_length, double tail_radius,
                         CArray tail_vertex, double tail_bend, double tail_twist,
                         double tail_spread, CArray film_vertices, IArray film_body,
                         int film_subdivisions, IArray act_qposadr, IArray act_dofadr,
                         CArray act_amplitude, CArray act_kp, CArray act_kv,
                         CArray act_tau_max, CArray act_points, double cycle, double mass) {
  PyCreature py;
  py.model_ref = model;
  Creature& c = py.creature;
  c.model = reinterpret_cast<const mjModel*>(model_address);
  c.fuselage = {fuselage_body, fuselage_radius, fuselage_length};
  c.tail.radius = tail_radius;
  c.tail.vertex = vec3(tail_vertex);
  c.tail_pose = {tail_bend, tail_twist, tail_spread};
  const size_t nf = film_body.size();
  if (film_vertices.size() != nf * 9) throw nb::value_error("film_vertices must be (F, 3, 3)");
  for (size_t f = 0; f < nf; ++f) {
    const double* v = film_vertices.data() + 9 * f;
    subdivide_triangle(film_body.data()[f], {v[0], v[1], v[2]}, {v[3], v[4], v[5]},
                       {v[6], v[7], v[8]}, film_subdivisions, &c.films);
  }
  const size_t na = act_qposadr.size();
  if (act_dofadr.size() != na || act_amplitude.size() != na || act_kp.size() != na ||
      act_kv.size() != na || act_tau_max.size() != na)
    throw nb::value_error("actuator arrays must all have one entry per actuator");
  const size_t np = na ? act_points.size() / na : 0;
  if (act_points.size() != na * np) throw nb::value_error("act_points must be (A, Nc)");
  for (size_t j = 0; j < na; ++j) {
    Actuator a;
    a.qposadr = act_qposadr.data()[j];
    a.dofadr = act_dofadr.data()[j];
    a.amplitude = act_amplitude.data()[j];
    a.kp = act_kp.data()[j];
    a.kv = act_kv.data()[j];
    a.tau_max = act_tau_max.data()[j];
    a.points.assign(act_points.data() + j * np, act_points.data() + (j + 1) * np);
    c.actuators.push_back(std::move(a));
  }
  c.cycle = cycle;
  c.mass = mass;
  return py;
}

nb::dict result_dict(const Result& r) {
  nb::dict out;
  out["fitness"] = r.fitness;
  out["time_aloft"] = r.time_aloft;
  out["end_reason"] = static_cast<int>(r.end_reason);
  out["distance_forward"] = r.distance_forward;
  out["mean_speed"] = r.mean_speed;
  out["mean_sink_rate"] = r.mean_sink_rate;
  out["mean_power_per_kg"] = r.mean_power_per_kg;
  out["final_position"] = nb::make_tuple(r.final_position[0], r.final_position[1],
                                         r.final_position[2]);
  out["steps"] = r.steps;
  out["error"] = r.error;
  out["path_fitness"] = r.path_fitness;
  out["group"] = static_cast<int>(r.group);
  out["heading_failure"] = r.heading_failure;
  out["mean_path_distance"] = r.mean_path_distance;
  out["max_path_distance"] = r.max_path_distance;
  out["completion"] = r.completion;
  const Recording& rec = r.recording;
  if (!rec.time.empty()) {
    const size_t rows = rec.time.size();
    nb::dict recd;
    recd["time"] = to_numpy(rec.time, {rows});
    recd["qpos"] = to_numpy(rec.qpos, {rows, static_cast<size_t>(rec.nq)});
    recd["qvel"] = to_numpy(rec.qvel, {rows, static_cast<size_t>(rec.nv)});
    recd["target"] = to_numpy(rec.target, {rows, static_cast<size_t>(rec.nu)});
    recd["energy"] = to_numpy(rec.energy, {rows});
    recd["tail_pose"] = to_numpy(rec.tail_pose, {rows, 3});
    if (!rec.path_target.empty()) recd["path_target"] = to_numpy(rec.path_target, {rows, 3});
    if (!rec.outputs.empty())
      recd["outputs"] = to_numpy(rec.outputs, {rows, static_cast<size_t>(rec.n_out)});
    out["recording"] = recd;
  }
  return out;
}

std::vector<nb::dict> py_run_batch(const std::vector<PyCreature*>& creatures,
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
  std::vector<Result> results;
  {
    nb::gil_scoped_release release;
    results = run_batch(jobs, settings, threads);
  }
  std::vector<nb::dict> out;
  out.reserve(results.size());
  for (const Result& r : results) out.push_back(result_dict(r));
  return out;
}

// Aero wrench on every body (nbody, 6) for a given state.
OutArray py_aero_wrench(const PyCreature& py, CArray qpos, CArray qvel,
                        const AeroParams& params, double tail_bend, double tail_twist,
                        double tail_spread) {
  const Creature& c = py.creature;
  const mjModel* m = c.model;
  if (qpos.size() != static_cast<size_t>(m->nq) || qvel.size() != static_cast<size_t>(m->nv))
    throw nb::value_error("qpos/qvel sizes do not match the model");
  ErrorGuard guard;
  mjData* d = mj_makeData(m);
  if (!d) throw std::runtime_error("mj_makeData failed");
  mju_copy(d->qpos, qpos.data(), m->nq);
  mju_copy(d->qvel, qvel.data(), m->nv);
  mj_kinematics(m, d);
  mj_comPos(m, d);
  mj_comVel(m, d);
  AeroScratch scratch;
  apply_aero(m, d, params, c.films, c.tail, {tail_bend, tail_twist, tail_spread}, c.fuselage,
             &scratch);
  std::vector<double> out(d->xfrc_applied, d->xfrc_applied + 6 * m->nbody);
  mj_deleteData(d);
  return to_numpy(std::move(out), {static_cast<size_t>(m->nbody), 6});
}

nb::dict patches_dict(const std::vector<Patch>& patches) {
  std::vector<double> centers, normals, areas, bodies;
  for (const Patch& p : patches) {
    centers.insert(centers.end(), p.center.begin(), p.center.end());
    normals.insert(normals.end(), p.normal.begin(), p.normal.end());
    areas.push_back(p.area);
    bodies.push_back(p.body);
  }
  const size_t n = patches.size();
  nb::dict out;
  out["center"] = to_numpy(centers, {n, 3});
  out["normal"] = to_numpy(normals, {n, 3});
  out["area"] = to_numpy(areas, {n});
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

  nb::class_<PyCreature>(m, "Creature")
      .def("__init__",
           [](PyCreature* self, nb::object model, uintptr_t address, int fuselage_body,
              double fuselage_radius, double fuselage_length, double tail_radius,
              CArray tail_vertex, double tail_bend, double tail_twist, double tail_spread,
              CArray film_vertices, IArray film_body, int film_subdivisions,
              IArray act_qposadr, IArray act_dofadr, CArray act_amplitude, CArray act_kp,
              CArray act_kv, CArray act_tau_max, CArray act_points, double cycle,
              double mass) {
             new (self) PyCreature(make_creature(
                 model, address, fuselage_body, fuselage_radius, fuselage_length, tail_radius,
                 tail_vertex, tail_bend, tail_twist, tail_spread, film_vertices, film_body,
                 film_subdivisions, act_qposadr, act_dofadr, act_amplitude, act_kp, act_kv,
                 act_tau_max, act_points, cycle, mass));
           },
           "model"_a, "model_address"_a, "fuselage_body"_a, "fuselage_radius"_a,
           "fuselage_length"_a, "tail_radius"_a, "tail_vertex"_a, "tail_bend"_a,
           "tail_twist"_a, "tail_spread"_a, "film_vertices"_a, "film_body"_a,
           "film_subdivisions"_a, "act_qposadr"_a, "act_dofadr"_a, "act_amplitude"_a,
           "act_kp"_a, "act_kv"_a, "act_tau_max"_a, "act_points"_a, "cycle"_a, "mass"_a)
      .def_prop_ro("film_patches",
                   [](const PyCreature& c) { return patches_dict(c.creature.films); })
      .def("tail_patches",
           [](const PyCreature& c, double bend, double twist, double spread) {
             std::vector<Patch> out;
             tail_patches(c.creature.tail, {bend, twist, spread}, c.creature.fuselage.body,
                          &out);
             return patches_dict(out);
           },
           "bend"_a, "twist"_a, "spread"_a);

  nb::class_<Brain>(m, "Brain")
      .def("__init__",
           [](Brain* self, int n_in, int n_hidden, int n_out, CArray w1, CArray w2) {
             if (n_in < 1 || n_hidden < 1 || n_out < 1)
               throw nb::value_error("brain sizes must be positive");
             if (w1.size() != static_cast<size_t>(n_in) * n_hidden ||
                 w2.size() != static_cast<size_t>(n_out) * n_hidden)
               throw nb::value_error("w1 must be (n_hidden, n_in) and w2 (n_out, n_hidden)");
             new (self) Brain();
             self->n_in = n_in, self->n_hidden = n_hidden, self->n_out = n_out;
             self->w1.assign(w1.data(), w1.data() + w1.size());
             self->w2.assign(w2.data(), w2.data() + w2.size());
           },
           "n_in"_a, "n_hidden"_a, "n_out"_a, "w1"_a, "w2"_a)
      .def_ro("n_in", &Brain::n_in)
      .def_ro("n_hidden", &Brain::n_hidden)
      .def_ro("n_out", &Brain::n_out)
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
           "points"_a, "lookahead"_a = 3, "target_time"_a = 1.0, "target_min"_a = 5.0)
      .def_prop_ro("length", &Path::length)
      .def("at", [](const Path& p, double s) { Vec3 v = p.at(s); return nb::make_tuple(v[0], v[1], v[2]); })
      .def("closest_point",
           [](const Path& p, CArray pos, int from) {
             ClosestPoint c = closest_point(p, pos.data(), from);
             return nb::make_tuple(c.segment, c.arc, c.distance,
                                   nb::make_tuple(c.point[0], c.point[1], c.point[2]));
           },
           "position"_a, "segment"_a = 0,
           "(segment, arc length s*, distance, point) of the closest point, searched from `segment`")
      .def("target_point",
           [](const Path& p, CArray pos, int from, double speed) {
             ClosestPoint c = closest_point(p, pos.data(), from);
             Vec3 t = target_point(p, c, speed);
             return nb::make_tuple(t[0], t[1], t[2]);
           },
           "position"_a, "segment"_a, "speed"_a);

  m.def("run_batch", &py_run_batch, "creatures"_a, "settings"_a, "threads"_a = 1,
        "brains"_a = std::vector<const Brain*>(), "paths"_a = std::vector<const Path*>(),
        "Fly every creature (with its brain and path, if given); one result dict each, in order.");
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
}
