// Periodic low-level controllers (the paper's eq. 1).
#pragma once

#include <cmath>

namespace patagia {

// eq. 1: piecewise-cosine interpolation of `n` periodic control points
// p[0..n-1] (p[n] = p[0]) at time t for a cycle of duration `cycle`.
inline double controller(const double* p, int n, double cycle, double t) {
  if (n <= 0 || !(cycle > 0.0)) return 0.0;
  double tau = std::fmod(t, cycle);
  if (tau < 0.0) tau += cycle;
  const double x = n * tau / cycle;
  int k = static_cast<int>(x);
  if (k >= n) k = n - 1;
  const double phi = (x - k) * 3.14159265358979323846;
  const double a = p[k], b = p[(k + 1) % n];
  return 0.5 * (a + b) + 0.5 * (a - b) * std::cos(phi);
}

}  // namespace patagia
