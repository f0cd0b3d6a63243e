#include "aero.h"

#include <cmath>

namespace patagia {
namespace {

constexpr double kPi = 3.14159265358979323846;

double sigmoid(double x) { return 1.0 / (1.0 + std::exp(-x)); }

double dot(const double a[3], const double b[3]) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

void cross(const double a[3], const double b[3], double out[3]) {
  out[0] = a[1] * b[2] - a[2] * b[1];
  out[1] = a[2] * b[0] - a[0] * b[2];
  out[2] = a[0] * b[1] - a[1] * b[0];
}

// x_world = R x_local for a row-major 3x3 rotation (MuJoCo's xmat layout).
void rotate(const double* mat, const double local[3], double world[3]) {
  for (int i = 0; i < 3; ++i) {
    world[i] = mat[3 * i] * local[0] + mat[3 * i + 1] * local[1] + mat[3 * i + 2] * local[2];
  }
}

void rotate_t(const double* mat, const double world[3], double local[3]) {
  for (int i = 0; i < 3; ++i) {
    local[i] = mat[i] * world[0] + mat[3 + i] * world[1] + mat[6 + i] * world[2];
  }
}

void add_wrench(mjData* d, int body, const double force[3], const double point[3]) {
  const double* com = d->xipos + 3 * body;
  double r[3] = {point[0] - com[0], point[1] - com[1], point[2] - com[2]};
  double torque[3];
  cross(r, force, torque);  // r x F (the paper's eq. 5 writes F x r, a sign slip)
  double* f = d->xfrc_applied + 6 * body;
  for (int i = 0; i < 3; ++i) {
    f[i] += force[i];
    f[3 + i] += torque[i];
  }
}

}  // namespace

namespace {

// Coefficients at alpha already in (-pi, pi], with its sine and cosine.
void coefficients_at(const AeroParams& p, double alpha, double s, double c, double* cl,
                     double* cd) {
  const double m = p.stall_sharpness;
  const double w = sigmoid(-m * (alpha - p.alpha_stall)) * sigmoid(m * (alpha + p.alpha_stall));
  const double attached = p.cl0 + p.cl_slope * alpha;
  *cl = w * attached + (1.0 - w) * p.cd_max * s * c;  // (CDmax/2) sin 2α
  *cd = p.cd0 + w * p.induced * attached * attached + (1.0 - w) * p.cd_max * s * s;
}

// The chord: the forward axis projected into the patch plane (unit). When
// the forward axis is normal to the patch, the in-plane stream direction
// stands in (needs the stream u); returns false if that fallback was needed
// but no u was given.
bool chord_of(const double normal[3], const double forward[3], const double u[3],
              double chord[3]) {
  const double fn = dot(forward, normal);
  for (int i = 0; i < 3; ++i) chord[i] = forward[i] - fn * normal[i];
  double cn = std::sqrt(dot(chord, chord));
  if (cn < 1e-9 && !u) return false;
  if (cn < 1e-9) {
    // forward axis normal to the patch: take the in-plane stream direction
    const double un = dot(u, normal);
    for (int i = 0; i < 3; ++i) chord[i] = -(u[i] - un * normal[i]);
    cn = std::sqrt(dot(chord, chord));
  }
  if (cn < 1e-12) {
    chord[0] = 1.0, chord[1] = chord[2] = 0.0;
    cn = 1.0;
  }
  for (int i = 0; i < 3; ++i) chord[i] /= cn;
  return true;
}

// eqs. 2-3 with the chord known; returns alpha.
double force_with_chord(const AeroParams& p, double area, const double normal[3],
                        const double chord[3], const double vel[3], double force[3]) {
  force[0] = force[1] = force[2] = 0.0;
  const double speed2 = dot(vel, vel);
  if (!(speed2 > 1e-18)) return 0.0;
  const double speed = std::sqrt(speed2);
  const double u[3] = {-vel[0] / speed, -vel[1] / speed, -vel[2] / speed};  // stream
  const double un = dot(u, normal);
  const double ux = -dot(u, chord);
  const double alpha = std::atan2(un, ux);
  const double r = std::sqrt(un * un + ux * ux);
  const double sa = r > 0.0 ? un / r : 0.0, ca = r > 0.0 ? ux / r : 1.0;
  double cl, cd;
  coefficients_at(p, alpha, sa, ca, &cl, &cd);
  // lift: perpendicular to the stream, toward the normal's side when the
  // air meets the leading edge first (cos α ≥ 0)
  double lift[3] = {normal[0] - un * u[0], normal[1] - un * u[1], normal[2] - un * u[2]};
  const double ln = std::sqrt(dot(lift, lift));
  const double q = 0.5 * p.rho * area * speed2;
  const double l = ln > 1e-12 ? (ca >= 0.0 ? 1.0 : -1.0) * q * cl / ln : 0.0;
  const double dr = q * cd;
  for (int i = 0; i < 3; ++i) force[i] = l * lift[i] + dr * u[i];
  return alpha;
}

}  // namespace

void coefficients(const AeroParams& p, double alpha, double* cl, double* cd) {
  // wrap to (-pi, pi]
  alpha = std::remainder(alpha, 2.0 * kPi);
  if (alpha <= -kPi) alpha += 2.0 * kPi;
  coefficients_at(p, alpha, std::sin(alpha), std::cos(alpha), cl, cd);
}

// eqs. 2-3: lift and drag on a patch
double patch_force(const AeroParams& p, double area, const double normal[3],
                   const double forward[3], const double vel[3], double force[3]) {
  const double speed2 = dot(vel, vel);
  if (!(speed2 > 1e-18)) {
    force[0] = force[1] = force[2] = 0.0;
    return 0.0;
  }
  const double speed = std::sqrt(speed2);
  const double u[3] = {-vel[0] / speed, -vel[1] / speed, -vel[2] / speed};
  double chord[3];
  chord_of(normal, forward, u, chord);
  return force_with_chord(p, area, normal, chord, vel, force);
}

void subdivide_triangle(int body, const Vec3& v0, const Vec3& v1, const Vec3& v2, int n,
                        std::vector<Patch>* out) {
  const double e1[3] = {v1[0] - v0[0], v1[1] - v0[1], v1[2] - v0[2]};
  const double e2[3] = {v2[0] - v0[0], v2[1] - v0[1], v2[2] - v0[2]};
  double nrm[3];
  cross(e1, e2, nrm);
  const double twice_area = std::sqrt(dot(nrm, nrm));
  if (twice_area < 1e-14 || n < 1) return;
  Vec3 normal{nrm[0] / twice_area, nrm[1] / twice_area, nrm[2] / twice_area};
  const double area = 0.5 * twice_area / (n * n);
  // barycentric grid: point(i, j) = v0 + (i e1 + j e2) / n
  auto centroid = [&](double a, double b) {
    return Vec3{v0[0] + (a * e1[0] + b * e2[0]) / n, v0[1] + (a * e1[1] + b * e2[1]) / n,
                v0[2] + (a * e1[2] + b * e2[2]) / n};
  };
  for (int i = 0; i < n; ++i) {
    for (int j = 0; i + j < n; ++j) {
      // upward triangle (i,j),(i+1,j),(i,j+1)
      out->push_back({body, centroid(i + 1.0 / 3.0, j + 1.0 / 3.0), normal, area});
      if (i + j + 1 < n) {  // downward triangle (i+1,j),(i,j+1),(i+1,j+1)
        out->push_back({body, centroid(i + 2.0 / 3.0, j + 2.0 / 3.0), normal, area});
      }
    }
  }
}

void tail_patches(const Tail& tail, const TailPose& pose, int body, std::vector<Patch>* out) {
  if (!(tail.radius > 0.0) || !(pose.spread > 0.0)) return;
  const double cb = std::cos(pose.bend), sb = std::sin(pose.bend);
  // midline points backward; positive bend (incidence) lowers the trailing edge
  const double mid[3] = {-cb, 0.0, -sb};
  const double n0[3] = {-sb, 0.0, cb};
  // twist: rotate the fan about its midline
  double mxn[3];
  cross(mid, n0, mxn);
  const double ct = std::cos(pose.twist), st = std::sin(pose.twist);
  double normal[3];
  for (int i = 0; i < 3; ++i) normal[i] = ct * n0[i] + st * mxn[i];
  double side[3];
  cross(normal, mid, side);  // in-plane, perpendicular to the midline
  const double theta = pose.spread;
  // eq. 6 applied to each half-fan of angle theta/2
  const double r = 8.0 * tail.radius * std::sin(theta / 4.0) / (3.0 * theta);
  const double area = 0.25 * tail.radius * tail.radius * theta;
  const double c = std::cos(theta / 4.0), s = std::sin(theta / 4.0);
  for (int sgn = -1; sgn <= 1; sgn += 2) {
    Patch patch;
    patch.body = body;
    patch.area = area;
    for (int i = 0; i < 3; ++i) {
      patch.center[i] = tail.vertex[i] + r * (c * mid[i] + sgn * s * side[i]);
      patch.normal[i] = normal[i];
    }
    out->push_back(patch);
  }
}

void point_velocity(const mjModel* m, const mjData* d, int body, const double point[3],
                    double vel[3]) {
  const double* cvel = d->cvel + 6 * body;  // [angular, linear at subtree_com of root]
  const double* origin = d->subtree_com + 3 * m->body_rootid[body];
  const double r[3] = {point[0] - origin[0], point[1] - origin[1], point[2] - origin[2]};
  double wxr[3];
  cross(cvel, r, wxr);
  for (int i = 0; i < 3; ++i) vel[i] = cvel[3 + i] + wxr[i];
}

namespace {

void apply_patches(const mjModel* m, mjData* d, const AeroParams& p,
                   const std::vector<Patch>& patches, const double forward[3]) {
  // the patches of one film are consecutive and share body and normal, so
  // the world normal and the chord are computed once per film
  int body = -1;
  const Vec3* local_normal = nullptr;
  double normal[3] = {0, 0, 0}, chord[3] = {1, 0, 0};
  bool chord_ok = true;
  for (const Patch& patch : patches) {
    const double* pos = d->xpos + 3 * patch.body;
    const double* mat = d->xmat + 9 * patch.body;
    if (patch.body != body || !local_normal || *local_normal != patch.normal) {
      body = patch.body;
      local_normal = &patch.normal;
      rotate(mat, patch.normal.data(), normal);
      chord_ok = chord_of(normal, forward, nullptr, chord);
    }
    double center[3], vel[3], force[3];
    rotate(mat, patch.center.data(), center);
    for (int i = 0; i < 3; ++i) center[i] += pos[i];
    point_velocity(m, d, patch.body, center, vel);
    double u[3];
    const double sp = std::sqrt(dot(vel, vel));
    if (sp > 1e-9) {
      if (!chord_ok) {  // forward axis normal to the film: per-patch fallback
        for (int i = 0; i < 3; ++i) u[i] = -vel[i] / sp;
        double c2[3];
        chord_of(normal, forward, u, c2);
        force_with_chord(p, patch.area, normal, c2, vel, force);
      } else {
        force_with_chord(p, patch.area, normal, chord, vel, force);
      }
      add_wrench(d, patch.body, force, center);
    }
  }
}

// eqs. 7-10: linear and angular resistance of the fuselage cylinder
void apply_cylinder(const mjModel* m, mjData* d, const AeroParams& p, const Fuselage& body) {
  const double alpha_n = 0.5 * p.rho * p.body_cd;
  const double R = body.radius, L = body.length;
  const double* mat = d->xmat + 9 * body.body;
  double vel[3];
  point_velocity(m, d, body.body, d->xipos + 3 * body.body, vel);
  const double speed = std::sqrt(dot(vel, vel));
  double* f = d->xfrc_applied + 6 * body.body;
  if (speed > 1e-12) {
    double axis[3] = {mat[0], mat[3], mat[6]};  // body x axis in world
    double c[3];
    cross(axis, vel, c);
    const double sin_theta = std::sqrt(dot(c, c)) / speed;
    const double area = 2.0 * R * L * sin_theta + kPi * R * R;  // eq. 7 projected area
    for (int i = 0; i < 3; ++i) f[i] -= alpha_n * area * speed * vel[i];
  }
  double w_local[3];
  rotate_t(mat, d->cvel + 6 * body.body, w_local);
  const double h = 0.5 * L + R;
  const double k_tumble = alpha_n * R * h * h * h * h;              // eqs. 8-9
  const double k_spin = 0.5 * alpha_n * (L + 2.0 * R) * R * R * R * R;  // eq. 10
  const double t_local[3] = {-k_spin * w_local[0] * std::fabs(w_local[0]),
                             -k_tumble * w_local[1] * std::fabs(w_local[1]),
                             -k_tumble * w_local[2] * std::fabs(w_local[2])};
  double t_world[3];
  rotate(mat, t_local, t_world);
  for (int i = 0; i < 3; ++i) f[3 + i] += t_world[i];
}

}  // namespace

void apply_aero(const mjModel* m, mjData* d, const AeroParams& p,
                const std::vector<Patch>& film_patches, const Tail& tail,
                const TailPose& pose, const Fuselage& fuselage,
                std::vector<Patch>* scratch) {
  mju_zero(d->xfrc_applied, 6 * m->nbody);
  if (!p.enabled) return;
  const double* bmat = d->xmat + 9 * fuselage.body;
  const double forward[3] = {bmat[0], bmat[3], bmat[6]};
  apply_patches(m, d, p, film_patches, forward);
  scratch->clear();
  tail_patches(tail, pose, fuselage.body, scratch);
  apply_patches(m, d, p, *scratch, forward);
  apply_cylinder(m, d, p, fuselage);
}

}  // namespace patagia
