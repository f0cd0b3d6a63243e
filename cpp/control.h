// Periodic low-level controllers (the paper's eq. 1).
#pragma once

#include <algorithm>
#include <cmath>

namespace patagia {

// Where time t falls in a cycle of n control points: segment k and cos(phi).
struct CyclePoint {
  int k = 0;
  double cos_phi = 1.0;
};

// The segment index is always in [0, n - 1], whatever t and cycle are: a NaN
// or infinite time gives segment 0 and a NaN cos(phi), never an out-of-range
// index (a double -> int conversion of NaN is undefined behaviour).
inline CyclePoint cycle_point(int n, double cycle, double t) {
  double tau = std::fmod(t, cycle);
  if (tau < 0.0) tau += cycle;
  const double x = n * tau / cycle;
  int k = 0;                                          // x < 1, and NaN
  if (x >= 1.0) k = x < n ? static_cast<int>(x) : n - 1;
  return {k, std::cos((x - k) * 3.14159265358979323846)};
}

// eq. 1 at a known cycle point: p[0..n-1] periodic (p[n] = p[0]).
inline double controller_at(const double* p, int n, CyclePoint c) {
  const double a = p[c.k], b = p[(c.k + 1) % n];
  return 0.5 * (a + b) + 0.5 * (a - b) * c.cos_phi;
}

// eq. 1: piecewise-cosine interpolation of `n` periodic control points
// p[0..n-1] (p[n] = p[0]) at time t for a cycle of duration `cycle`.
inline double controller(const double* p, int n, double cycle, double t) {
  if (n <= 0 || !(cycle > 0.0)) return 0.0;
  return controller_at(p, n, cycle_point(n, cycle, t));
}

// Research option (sim.controller = "fourier"): the trigonometric polynomial
// of lowest degree through the n periodic control points, p_j at x = j of
// x in [0, n), instead of eq. 1's half cosines, which stop the joint at
// every point. Smooth, and a sinusoid where the points sample one.
// Coefficients, n of them: a0, then (a_m, b_m) for m = 1 .. (n-1)/2, then for
// even n the Nyquist term's.
constexpr int kMaxFourierPoints = 32;
inline void fourier_coefficients(const double* p, int n, double* out) {
  const double two_pi = 2.0 * 3.14159265358979323846;
  double a0 = 0.0;
  for (int j = 0; j < n; ++j) a0 += p[j];
  out[0] = a0 / n;
  const int mmax = (n - 1) / 2;
  for (int m = 1; m <= mmax; ++m) {
    double a = 0.0, b = 0.0;
    for (int j = 0; j < n; ++j) {
      const double w = two_pi * m * j / n;
      a += p[j] * std::cos(w);
      b += p[j] * std::sin(w);
    }
    out[2 * m - 1] = 2.0 * a / n;
    out[2 * m] = 2.0 * b / n;
  }
  if (n % 2 == 0) {
    double ny = 0.0;
    for (int j = 0; j < n; ++j) ny += (j % 2 ? -p[j] : p[j]);
    out[n - 1] = ny / n;
  }
}

// The basis at time t of a cycle: cos and sin of 2π m x / n, and cos(π x).
struct FourierPoint {
  int n = 0;
  double c[kMaxFourierPoints / 2 + 1] = {};
  double s[kMaxFourierPoints / 2 + 1] = {};
  double nyquist = 0.0;
};

inline FourierPoint fourier_point(int n, double cycle, double t) {
  FourierPoint f;
  f.n = n;
  double tau = std::fmod(t, cycle);
  if (tau < 0.0) tau += cycle;
  const double x = n * tau / cycle;
  const double two_pi = 2.0 * 3.14159265358979323846;
  for (int m = 1; m <= (n - 1) / 2; ++m) {
    f.c[m] = std::cos(two_pi * m * x / n);
    f.s[m] = std::sin(two_pi * m * x / n);
  }
  f.nyquist = n % 2 == 0 ? std::cos(3.14159265358979323846 * x) : 0.0;
  return f;
}

// The Fourier controller at a known basis, clipped to [-1, 1] (a trigonometric
// interpolant can overshoot its points).
inline double fourier_at(const double* coef, const FourierPoint& f) {
  double u = coef[0];
  for (int m = 1; m <= (f.n - 1) / 2; ++m) u += coef[2 * m - 1] * f.c[m] + coef[2 * m] * f.s[m];
  if (f.n % 2 == 0) u += coef[f.n - 1] * f.nyquist;
  return std::clamp(u, -1.0, 1.0);
}

inline double fourier_controller(const double* p, int n, double cycle, double t) {
  if (n <= 0 || n > kMaxFourierPoints || !(cycle > 0.0)) return 0.0;
  double coef[kMaxFourierPoints];
  fourier_coefficients(p, n, coef);
  return fourier_at(coef, fourier_point(n, cycle, t));
}

}  // namespace patagia

#include <vector>

namespace patagia {

// Bipolar sigmoid, range (-1, 1): the network's activation.
inline double bipolar_sigmoid(double x) { return 2.0 / (1.0 + std::exp(-x)) - 1.0; }

// Where each block of the stage-2 network's inputs and outputs sits. The
// layout is defined once, by Python's brain.Layout: the weight vector and the
// brain files are Python's (its model layer is plain data, with no MuJoCo and
// no _core), so Python owns the sizes and hands the loop these offsets; the
// loop computes none of them.
struct NetLayout {
  int n_wing = 0;       // wing DOFs the network drives (the creature's actuators)
  int in_target = 0;    // 3: target point relative to the fuselage, body axes
  int in_velocity = 0;  // 3: fuselage velocity, body axes
  int in_gyro = 0;      // 3: angular velocity, or the down direction, body axes
  int in_previous = 0;  // n_previous: the last step's outputs 0 .. n_previous - 1
  int n_previous = 0;
  int in_bias = 0;      // 1: constant 1
  int out_wing = 0;     // 2 n_wing: scaling s and phase p per wing DOF
  int out_tail = 0;     // 3: tail bend, twist, spread
  int out_cycle = 0;    // 1: cycle duration D

  // every block lies inside n_in inputs and n_out outputs
  bool fits(int n_in, int n_out) const {
    auto in = [](int at, int n, int size) { return at >= 0 && n >= 0 && at + n <= size; };
    return n_wing >= 0 && in(in_target, 3, n_in) && in(in_velocity, 3, n_in) &&
           in(in_gyro, 3, n_in) && in(in_previous, n_previous, n_in) &&
           n_previous <= n_out && in(in_bias, 1, n_in) && in(out_wing, 2 * n_wing, n_out) &&
           in(out_tail, 3, n_out) && in(out_cycle, 1, n_out);
  }
};

// Feed-forward network of stage 2 (DESIGN.md §2.6): one hidden layer, bias
// as an input, no output bias; what its inputs and outputs mean is `layout`.
struct Brain {
  int n_in = 0, n_hidden = 0, n_out = 0;
  std::vector<double> w1;  // (n_hidden, n_in), row-major
  std::vector<double> w2;  // (n_out, n_hidden), row-major
  NetLayout layout;

  void forward(const double* in, double* hidden, double* out) const {
    for (int h = 0; h < n_hidden; ++h) {
      double a = 0.0;
      const double* w = w1.data() + static_cast<size_t>(h) * n_in;
      for (int i = 0; i < n_in; ++i) a += w[i] * in[i];
      hidden[h] = bipolar_sigmoid(a);
    }
    for (int o = 0; o < n_out; ++o) {
      double a = 0.0;
      const double* w = w2.data() + static_cast<size_t>(o) * n_hidden;
      for (int h = 0; h < n_hidden; ++h) a += w[h] * hidden[h];
      out[o] = bipolar_sigmoid(a);
    }
  }
};

// Time warp of the phase transformation (Fig. 14): monotone for |p| < 1,
// maps one cycle [0, D) onto itself.
inline double time_warp(double tau, double p, double cycle) {
  const double two_pi = 6.283185307179586;
  return tau + (p * cycle / two_pi) * std::sin(two_pi * tau / cycle);
}

}  // namespace patagia
