// Simplified aerodynamics of the paper (Force on the Triangular Film, Force on
// the Cylinder): lift/drag curves, film patches, the two-sub-fan tail and the
// fuselage's linear and angular resistance. Pure functions of the state.
#pragma once

#include <array>
#include <limits>
#include <vector>

#include <mujoco/mujoco.h>

namespace patagia {

using Vec3 = std::array<double, 3>;

// Coefficient curves (DESIGN.md §2.4), all angles in radians. No defaults
// here: Table 1 lives in config.py, and Python sets every field (NaN until then).
struct AeroParams {
  static constexpr double kUnset = std::numeric_limits<double>::quiet_NaN();
  bool enabled = false;
  double rho = kUnset;              // air density, kg/m^3
  double cl0 = kUnset;              // lift at zero angle of attack
  double cl_slope = kUnset;         // dCL/dalpha, 1/rad
  double alpha_stall = kUnset;      // rad
  double stall_sharpness = kUnset;  // M
  double cd0 = kUnset;
  double induced = kUnset;          // ki
  double cd_max = kUnset;
  double body_cd = kUnset;          // C_D of the fuselage cylinder (eqs. 7-10), and of spars
};

// One flat aerodynamic surface element, fixed in the frame of `body`.
struct Patch {
  int body = 0;       // MuJoCo body id carrying the patch
  Vec3 center{};      // patch centre, body frame
  Vec3 normal{};      // unit normal, body frame
  double area = 0.0;  // m^2
  // the fraction of `area` the air meets: 1, or less where film shielding
  // (docs/model.md) finds other film above the patch; the force scales with it
  double exposed = 1.0;
};

// Fan tail at the rear of the fuselage (DESIGN §2.2, eq. 6).
struct TailPose {
  double bend = 0.0;    // incidence about the body's y axis, rad
  double twist = 0.0;   // roll about the fan midline, rad
  double spread = 0.0;  // fan angle, rad
};

struct Tail {
  double radius = 0.0;  // 0 means no tail
  Vec3 vertex{};        // fan vertex, fuselage frame
};

// A cylinder that feels eqs. 7-10's resistance: the fuselage (a capsule of
// cylinder length `length` along its body's x) and, with aero.spar_drag, each
// wing spar (along its body's z). Its centre is its body's centre of mass.
struct Cylinder {
  int body = 0;
  double radius = 0.0;
  double length = 0.0;
  int axis = 0;  // the body axis it lies along: 0 x, 2 z
};

// Lift and drag coefficients at angle of attack alpha (any real value).
void coefficients(const AeroParams& p, double alpha, double* cl, double* cd);

// eqs. 2-3: force on one flat patch of area `area` and unit normal `normal`
// moving with velocity `vel`; `forward` is the chord reference direction.
// Returns the angle of attack used (0 when the patch is still).
double patch_force(const AeroParams& p, double area, const double normal[3],
                   const double forward[3], const double vel[3], double force[3]);

// Cut triangle (v0, v1, v2) into n*n equal sub-triangles, appended to `out`.
void subdivide_triangle(int body, const Vec3& v0, const Vec3& v1, const Vec3& v2,
                        int n, std::vector<Patch>* out);

// A film triangle fixed in the frame of `body` (vertices in that frame).
struct FilmTriangle {
  int body = 0;
  Vec3 v0{}, v1{}, v2{};
};

// Film shielding (docs/model.md, "Film shielding"): the exposed fraction of
// every patch that subdivide_triangle(…, n, …) cuts from `films`, in the same
// order, at the pose of `d` (xpos and xmat computed): the share of the patch
// from which the ray along its normal meets no other film triangle ahead.
// Where k films lie level (the ray meets them within 1e-9 m), each keeps 1/k
// of that point, so k coincident triangles count once, and a left and right
// wing that overlap in one plane share it alike. Each patch is sampled at
// kShieldSamples² points. Two patches that are mirror images across the xz
// plane of `mirror_body` (the fuselage) get the mean of their two values.
constexpr int kShieldSamples = 8;
std::vector<double> film_exposure(const mjData* d, int mirror_body,
                                  const std::vector<FilmTriangle>& films, int n);

// The two sub-fans of the tail for a given pose, in the fuselage frame.
void tail_patches(const Tail& tail, const TailPose& pose, int body,
                  std::vector<Patch>* out);

// Velocity (world frame) of a point fixed to `body`, from d->cvel.
void point_velocity(const mjModel* m, const mjData* d, int body, const double point[3],
                    double vel[3]);

// Per-episode work space of apply_aero: the tail's two sub-fan patches for
// the last pose they were built for, and per-patch arrays.
struct AeroScratch {
  bool tail_valid = false;
  TailPose tail_pose;
  std::vector<Patch> tail;
  std::vector<double> u, un, ux, speed2, alpha, ex;
};

// Accumulates every aerodynamic force and torque into d->xfrc_applied.
// Requires positions and velocities computed (mj_step1 or mj_forward).
// `scratch` keeps the tail patches while the tail's pose stays the same.
void apply_aero(const mjModel* m, mjData* d, const AeroParams& p,
                const std::vector<Patch>& film_patches, const Tail& tail,
                const TailPose& pose, const Cylinder& fuselage,
                const std::vector<Cylinder>& spars, AeroScratch* scratch);

}  // namespace patagia
