#include "aero.h"

#include <cmath>

#if defined(PATAGIA_MVEC)
#include <emmintrin.h>
// glibc's libmvec (x86-64 vector ABI, 2 lanes): the names GCC itself emits
extern "C" __m128d _ZGVbN2vv_atan2(__m128d, __m128d);
extern "C" __m128d _ZGVbN2v_exp(__m128d);
#endif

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

}  // namespace

namespace {

// The stall blend w = σ(−M(α−αs))·σ(M(α+αs)) with one exp: with E = e^{Mα}
// and K = e^{−Mαs}, w = 1/((1 + E·K)(1 + K/E)) = E / ((1 + E·K)(E + K)).
constexpr double kMaxExp = 600.0;  // beyond this |exponent| the one-exp form overflows

double stall_blend(double m, double alpha, double alpha_stall) {
  const double x = m * alpha;
  const double k = m * alpha_stall;
  if (std::fabs(x) < kMaxExp && k < kMaxExp) {
    const double e = std::exp(x), kk = std::exp(-k);
    return e / ((1.0 + e * kk) * (e + kk));
  }
  return sigmoid(-m * (alpha - alpha_stall)) * sigmoid(m * (alpha + alpha_stall));
}

// CL and CD (DESIGN §2.4) for the stall blend w at alpha in (-pi, pi], with
// its sine and cosine.
void blended(const AeroParams& p, double w, double alpha, double s, double c, double* cl,
             double* cd) {
  const double attached = p.cl0 + p.cl_slope * alpha;
  *cl = w * attached + (1.0 - w) * p.cd_max * s * c;  // (CDmax/2) sin 2α
  *cd = p.cd0 + w * p.induced * attached * attached + (1.0 - w) * p.cd_max * s * s;
}

void coefficients_at(const AeroParams& p, double alpha, double s, double c, double* cl,
                     double* cd) {
  blended(p, stall_blend(p.stall_sharpness, alpha, p.alpha_stall), alpha, s, c, cl, cd);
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

// eqs. 2-3 from the stream u (unit, against the motion), its components
// un = u·n̂ and ux = −u·ĉ, α = atan2(un, ux) and the stall blend w; every
// vector in one frame.
void stream_force(const AeroParams& p, double area, double speed2, const double normal[3],
                  const double u[3], double un, double ux, double alpha, double w,
                  double force[3]) {
  const double r = std::sqrt(un * un + ux * ux);
  const double inv_r = r > 0.0 ? 1.0 / r : 0.0;
  const double sa = un * inv_r, ca = r > 0.0 ? ux * inv_r : 1.0;
  double cl, cd;
  blended(p, w, alpha, sa, ca, &cl, &cd);
  // lift: perpendicular to the stream, toward the normal's side when the
  // air meets the leading edge first (cos α ≥ 0)
  const double lift[3] = {normal[0] - un * u[0], normal[1] - un * u[1], normal[2] - un * u[2]};
  const double ln = std::sqrt(dot(lift, lift));
  const double q = 0.5 * p.rho * area * speed2;
  const double l = ln > 1e-12 ? (ca >= 0.0 ? 1.0 : -1.0) * q * cl / ln : 0.0;
  const double dr = q * cd;
  for (int i = 0; i < 3; ++i) force[i] = l * lift[i] + dr * u[i];
}

// eqs. 2-3 with the chord known; returns alpha. Every vector in one frame.
double force_with_chord(const AeroParams& p, double area, const double normal[3],
                        const double chord[3], const double vel[3], double force[3]) {
  force[0] = force[1] = force[2] = 0.0;
  const double speed2 = dot(vel, vel);
  if (!(speed2 > 1e-18)) return 0.0;
  const double inv_speed = 1.0 / std::sqrt(speed2);
  const double u[3] = {-vel[0] * inv_speed, -vel[1] * inv_speed, -vel[2] * inv_speed};  // stream
  const double un = dot(u, normal);
  const double ux = -dot(u, chord);
  const double alpha = std::atan2(un, ux);
  stream_force(p, area, speed2, normal, u, un, ux, alpha,
               stall_blend(p.stall_sharpness, alpha, p.alpha_stall), force);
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

namespace {

// The n*n sub-triangles of a triangle cut on its barycentric grid, in the
// order of the patches: visit(i, j, up) for the upward triangle (i,j),
// (i+1,j), (i,j+1) and then, where it fits, the downward (i+1,j), (i,j+1),
// (i+1,j+1) (grid point (a, b) = v0 + (a e1 + b e2) / n).
template <class Visit>
void for_each_subtriangle(int n, Visit visit) {
  for (int i = 0; i < n; ++i) {
    for (int j = 0; i + j < n; ++j) {
      visit(i, j, true);
      if (i + j + 1 < n) visit(i, j, false);
    }
  }
}

// (v1 - v0) x (v2 - v0) and its length (twice the area): a triangle below
// 1e-14 is cut into no patches.
double triangle_normal(const Vec3& v0, const Vec3& v1, const Vec3& v2, double nrm[3]) {
  const double e1[3] = {v1[0] - v0[0], v1[1] - v0[1], v1[2] - v0[2]};
  const double e2[3] = {v2[0] - v0[0], v2[1] - v0[1], v2[2] - v0[2]};
  cross(e1, e2, nrm);
  return std::sqrt(dot(nrm, nrm));
}

constexpr double kMinTwiceArea = 1e-14;

}  // namespace

void subdivide_triangle(int body, const Vec3& v0, const Vec3& v1, const Vec3& v2, int n,
                        std::vector<Patch>* out) {
  const double e1[3] = {v1[0] - v0[0], v1[1] - v0[1], v1[2] - v0[2]};
  const double e2[3] = {v2[0] - v0[0], v2[1] - v0[1], v2[2] - v0[2]};
  double nrm[3];
  const double twice_area = triangle_normal(v0, v1, v2, nrm);
  if (twice_area < kMinTwiceArea || n < 1) return;
  Vec3 normal{nrm[0] / twice_area, nrm[1] / twice_area, nrm[2] / twice_area};
  const double area = 0.5 * twice_area / (n * n);
  // barycentric grid: point(i, j) = v0 + (i e1 + j e2) / n
  auto centroid = [&](double a, double b) {
    return Vec3{v0[0] + (a * e1[0] + b * e2[0]) / n, v0[1] + (a * e1[1] + b * e2[1]) / n,
                v0[2] + (a * e1[2] + b * e2[2]) / n};
  };
  for_each_subtriangle(n, [&](int i, int j, bool up) {
    const double off = up ? 1.0 / 3.0 : 2.0 / 3.0;
    out->push_back({body, centroid(i + off, j + off), normal, area});
  });
}

namespace {

// A film triangle at one pose, world frame: v0, its edges and its unit normal.
struct Placed {
  double v0[3], e1[3], e2[3], normal[3];
};

constexpr double kLevel = 1e-9;  // m: a film this close along the normal is level

// Where the ray p + t n meets film g: t, or NaN when it misses g or sees it
// edge-on (|n . normal_g| <= 1e-9). (Moller-Trumbore ray-triangle test.)
double ray_meets(const Placed& g, const double p[3], const double n[3]) {
  constexpr double kMiss = std::numeric_limits<double>::quiet_NaN();
  if (!(std::fabs(dot(n, g.normal)) > 1e-9)) return kMiss;
  double pv[3], tv[3], qv[3];
  cross(n, g.e2, pv);
  const double det = dot(g.e1, pv);
  for (int i = 0; i < 3; ++i) tv[i] = p[i] - g.v0[i];
  const double u = dot(tv, pv) / det;
  if (u < 0.0 || u > 1.0) return kMiss;
  cross(tv, g.e1, qv);
  const double v = dot(n, qv) / det;
  if (v < 0.0 || u + v > 1.0) return kMiss;
  return dot(g.e2, qv) / det;
}

}  // namespace

std::vector<double> film_exposure(const mjData* d, int mirror_body,
                                  const std::vector<FilmTriangle>& films, int n) {
  std::vector<Placed> placed(films.size());
  std::vector<bool> cut(films.size());  // cut into patches (not degenerate)
  for (size_t f = 0; f < films.size(); ++f) {
    const FilmTriangle& t = films[f];
    const double* mat = d->xmat + 9 * t.body;
    const double* pos = d->xpos + 3 * t.body;
    double nrm[3];
    cut[f] = triangle_normal(t.v0, t.v1, t.v2, nrm) >= kMinTwiceArea;
    double w[3][3];
    const Vec3* v[3] = {&t.v0, &t.v1, &t.v2};
    for (int k = 0; k < 3; ++k) {
      rotate(mat, v[k]->data(), w[k]);
      for (int i = 0; i < 3; ++i) w[k][i] += pos[i];
    }
    Placed& pl = placed[f];
    for (int i = 0; i < 3; ++i) {
      pl.v0[i] = w[0][i];
      pl.e1[i] = w[1][i] - w[0][i];
      pl.e2[i] = w[2][i] - w[0][i];
    }
    cross(pl.e1, pl.e2, pl.normal);
    const double len = std::sqrt(dot(pl.normal, pl.normal));
    for (int i = 0; i < 3; ++i) pl.normal[i] = len > 0.0 ? pl.normal[i] / len : 0.0;
  }
  std::vector<double> out;
  std::vector<Vec3> centroids;
  if (n < 1) return out;
  const double samples = kShieldSamples * kShieldSamples;
  for (size_t f = 0; f < films.size(); ++f) {
    if (!cut[f]) continue;
    const Placed& pf = placed[f];
    for_each_subtriangle(n, [&](int i, int j, bool up) {
      // the patch's corners on the grid of film f, then kShieldSamples² points inside it
      const double ca[3] = {up ? i + 0.0 : i + 1.0, up ? i + 1.0 : i + 0.0, up ? i + 0.0 : i + 1.0};
      const double cb[3] = {up ? j + 0.0 : j + 0.0, up ? j + 0.0 : j + 1.0, up ? j + 1.0 : j + 1.0};
      double open = 0.0;
      for_each_subtriangle(kShieldSamples, [&](int p, int q, bool inner_up) {
        const double off = inner_up ? 1.0 / 3.0 : 2.0 / 3.0;
        const double sa = (p + off) / kShieldSamples, sb = (q + off) / kShieldSamples;
        const double a = (ca[0] + sa * (ca[1] - ca[0]) + sb * (ca[2] - ca[0])) / n;
        const double b = (cb[0] + sa * (cb[1] - cb[0]) + sb * (cb[2] - cb[0])) / n;
        double point[3];
        for (int k = 0; k < 3; ++k) point[k] = pf.v0[k] + a * pf.e1[k] + b * pf.e2[k];
        // covered by a film ahead along the normal; level with k others: a 1/(k+1) share
        int level = 1;
        bool covered = false;
        for (size_t g = 0; g < films.size() && !covered; ++g) {
          if (g == f || !cut[g]) continue;
          const double t = ray_meets(placed[g], point, pf.normal);
          covered = t > kLevel;
          level += std::fabs(t) <= kLevel;
        }
        if (!covered) open += 1.0 / level;
      });
      out.push_back(open / samples);
      // the patch's centroid in the frame of mirror_body
      double c[3], rel[3];
      const double off = up ? 1.0 / 3.0 : 2.0 / 3.0;
      for (int k = 0; k < 3; ++k)
        rel[k] = pf.v0[k] + ((i + off) * pf.e1[k] + (j + off) * pf.e2[k]) / n -
                 d->xpos[3 * mirror_body + k];
      rotate_t(d->xmat + 9 * mirror_body, rel, c);
      centroids.push_back({c[0], c[1], c[2]});
    });
  }
  // Mirror-image patches get one value, their mean: the rule is symmetric, but
  // the two wings' coordinates round differently, and a sample on another
  // film's edge could fall in on one side and out on the other.
  constexpr double kSame = 1e-9;  // m
  std::vector<bool> paired(out.size());
  for (size_t i = 0; i < out.size(); ++i) {
    const Vec3& a = centroids[i];
    if (paired[i] || std::fabs(a[1]) <= kSame) continue;
    for (size_t j = i + 1; j < out.size(); ++j) {
      const Vec3& b = centroids[j];
      if (paired[j] || std::fabs(a[0] - b[0]) > kSame || std::fabs(a[1] + b[1]) > kSame ||
          std::fabs(a[2] - b[2]) > kSame)
        continue;
      out[i] = out[j] = 0.5 * (out[i] + out[j]);
      paired[i] = paired[j] = true;
      break;
    }
  }
  return out;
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

// atan2 and exp over whole arrays (n even): glibc's vector math library
// (libmvec, 2 lanes, dispatched at run time to the best SSE code) where the
// build found it, else the scalar libm calls.
void atan2_all(const double* y, const double* x, double* out, size_t n) {
#if defined(PATAGIA_MVEC)
  for (size_t i = 0; i < n; i += 2)
    _mm_storeu_pd(out + i, _ZGVbN2vv_atan2(_mm_loadu_pd(y + i), _mm_loadu_pd(x + i)));
#else
  for (size_t i = 0; i < n; ++i) out[i] = std::atan2(y[i], x[i]);
#endif
}

void exp_all(const double* x, double* out, size_t n) {
#if defined(PATAGIA_MVEC)
  for (size_t i = 0; i < n; i += 2) _mm_storeu_pd(out + i, _ZGVbN2v_exp(_mm_loadu_pd(x + i)));
#else
  for (size_t i = 0; i < n; ++i) out[i] = std::exp(x[i]);
#endif
}

// The frame of one body: the patch velocity is v_origin + ω × c with c the
// patch's fixed local centre, so every patch is handled in body coordinates.
struct BodyFrame {
  const double* mat = nullptr;
  double w[3], v0[3], fwd[3];  // body frame: ω, origin velocity, forward axis
};

BodyFrame body_frame(const mjModel* m, const mjData* d, int body, const double forward[3]) {
  BodyFrame f;
  f.mat = d->xmat + 9 * body;
  double v_world[3];
  point_velocity(m, d, body, d->xpos + 3 * body, v_world);
  rotate_t(f.mat, v_world, f.v0);
  rotate_t(f.mat, d->cvel + 6 * body, f.w);
  rotate_t(f.mat, forward, f.fwd);
  return f;
}

// Adds a body-frame force and torque about the body origin to xfrc_applied
// (world frame, torque about the body's centre of mass).
void add_body_wrench(mjData* d, int body, const double* mat, const double f_local[3],
                     const double t_local[3]) {
  double fw[3], tw[3], arm[3], extra[3];
  rotate(mat, f_local, fw);
  rotate(mat, t_local, tw);
  const double* pos = d->xpos + 3 * body;
  const double* com = d->xipos + 3 * body;
  for (int i = 0; i < 3; ++i) arm[i] = pos[i] - com[i];
  cross(arm, fw, extra);
  double* out = d->xfrc_applied + 6 * body;
  for (int i = 0; i < 3; ++i) {
    out[i] += fw[i];
    out[3 + i] += tw[i] + extra[i];
  }
}

// eqs. 2-3 on every patch, in three passes so that atan2 and exp run over
// arrays: (1) stream direction and its components along normal and chord,
// (2) α and e^{Mα}, (3) coefficients and forces, summed per body in the
// body's frame (torque c × F about the origin) and added once per body.
void apply_patches(const mjModel* m, mjData* d, const AeroParams& p,
                   const std::vector<Patch>& patches, const double forward[3],
                   AeroScratch* scratch) {
  const size_t n = patches.size();
  if (n == 0) return;
  const size_t padded = n + (n & 1);
  AeroScratch& s = *scratch;
  s.u.resize(3 * padded);
  s.un.resize(padded);
  s.ux.resize(padded);
  s.speed2.resize(padded);
  s.alpha.resize(padded);
  s.ex.resize(padded);
  s.un[padded - 1] = 0.0, s.ux[padded - 1] = 1.0;  // the pad lane
  // pass 1
  int body = -1;
  BodyFrame frame;
  const Vec3* local_normal = nullptr;
  double chord[3] = {1, 0, 0};
  bool chord_ok = true;
  for (size_t i = 0; i < n; ++i) {
    const Patch& patch = patches[i];
    if (patch.body != body) {
      body = patch.body;
      frame = body_frame(m, d, body, forward);
      local_normal = nullptr;
    }
    const double* normal = patch.normal.data();
    if (!local_normal || *local_normal != patch.normal) {
      local_normal = &patch.normal;
      chord_ok = chord_of(normal, frame.fwd, nullptr, chord);
    }
    double vel[3];
    cross(frame.w, patch.center.data(), vel);
    for (int k = 0; k < 3; ++k) vel[k] += frame.v0[k];
    const double sp2 = dot(vel, vel);
    double* u = s.u.data() + 3 * i;
    if (!(sp2 > 1e-18)) {  // still air on this patch: no force
      s.speed2[i] = 0.0, s.un[i] = 0.0, s.ux[i] = 1.0;
      u[0] = u[1] = u[2] = 0.0;
      continue;
    }
    const double inv_speed = 1.0 / std::sqrt(sp2);
    for (int k = 0; k < 3; ++k) u[k] = -vel[k] * inv_speed;  // stream
    double c2[3];
    const double* ch = chord;
    if (!chord_ok) {  // forward axis normal to the film: per-patch fallback
      chord_of(normal, frame.fwd, u, c2);
      ch = c2;
    }
    s.speed2[i] = sp2;
    s.un[i] = dot(u, normal);
    s.ux[i] = -dot(u, ch);
  }
  // pass 2
  atan2_all(s.un.data(), s.ux.data(), s.alpha.data(), padded);
  const double mk = p.stall_sharpness;
  const double k = std::exp(-mk * p.alpha_stall);
  const bool one_exp = mk * p.alpha_stall < kMaxExp && mk * kPi < kMaxExp;
  if (one_exp) {
    for (size_t i = 0; i < padded; ++i) s.ex[i] = mk * s.alpha[i];
    exp_all(s.ex.data(), s.ex.data(), padded);
  }
  // pass 3
  body = -1;
  double f_sum[3] = {0, 0, 0}, t_sum[3] = {0, 0, 0};
  const double* mat = nullptr;
  for (size_t i = 0; i < n; ++i) {
    const Patch& patch = patches[i];
    if (patch.body != body) {
      if (body >= 0) add_body_wrench(d, body, mat, f_sum, t_sum);
      body = patch.body;
      mat = d->xmat + 9 * body;
      f_sum[0] = f_sum[1] = f_sum[2] = t_sum[0] = t_sum[1] = t_sum[2] = 0.0;
    }
    const double sp2 = s.speed2[i];
    if (!(sp2 > 0.0)) continue;
    const double* u = s.u.data() + 3 * i;
    const double alpha = s.alpha[i], e = s.ex[i];
    const double w = one_exp ? e / ((1.0 + e * k) * (e + k))
                             : stall_blend(mk, alpha, p.alpha_stall);
    double force[3], torque[3];
    stream_force(p, patch.area * patch.exposed, sp2, patch.normal.data(), u, s.un[i], s.ux[i],
                 alpha, w, force);
    cross(patch.center.data(), force, torque);  // r x F (eq. 5 writes F x r, a sign slip)
    for (int j = 0; j < 3; ++j) {
      f_sum[j] += force[j];
      t_sum[j] += torque[j];
    }
  }
  add_body_wrench(d, body, mat, f_sum, t_sum);
}

// eqs. 7-10: linear and angular resistance of a cylinder (the fuselage, a spar)
void apply_cylinder(const mjModel* m, mjData* d, const AeroParams& p, const Cylinder& body) {
  const double alpha_n = 0.5 * p.rho * p.body_cd;
  const double R = body.radius, L = body.length;
  const int a = body.axis;
  const double* mat = d->xmat + 9 * body.body;
  double vel[3];
  point_velocity(m, d, body.body, d->xipos + 3 * body.body, vel);
  const double speed = std::sqrt(dot(vel, vel));
  double* f = d->xfrc_applied + 6 * body.body;
  if (speed > 1e-12) {
    double axis[3] = {mat[a], mat[3 + a], mat[6 + a]};  // the cylinder's axis in world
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
  double t_local[3];
  for (int i = 0; i < 3; ++i)
    t_local[i] = -(i == a ? k_spin : k_tumble) * w_local[i] * std::fabs(w_local[i]);
  double t_world[3];
  rotate(mat, t_local, t_world);
  for (int i = 0; i < 3; ++i) f[3 + i] += t_world[i];
}

}  // namespace

void apply_aero(const mjModel* m, mjData* d, const AeroParams& p,
                const std::vector<Patch>& film_patches, const Tail& tail,
                const TailPose& pose, const Cylinder& fuselage,
                const std::vector<Cylinder>& spars, AeroScratch* scratch) {
  mju_zero(d->xfrc_applied, 6 * m->nbody);
  if (!p.enabled) return;
  const double* bmat = d->xmat + 9 * fuselage.body;
  const double forward[3] = {bmat[0], bmat[3], bmat[6]};
  apply_patches(m, d, p, film_patches, forward, scratch);
  AeroScratch& s = *scratch;
  if (!s.tail_valid || s.tail_pose.bend != pose.bend || s.tail_pose.twist != pose.twist ||
      s.tail_pose.spread != pose.spread) {  // the tail's patches move only with its pose
    s.tail.clear();
    tail_patches(tail, pose, fuselage.body, &s.tail);
    s.tail_pose = pose;
    s.tail_valid = true;
  }
  apply_patches(m, d, p, s.tail, forward, scratch);
  apply_cylinder(m, d, p, fuselage);
  for (const Cylinder& spar : spars) apply_cylinder(m, d, p, spar);
}

}  // namespace patagia
