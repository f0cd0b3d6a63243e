#include "path.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace patagia {

void Path::finalize() {
  for (const Vec3& q : points)
    for (double c : q)
      if (!(std::fabs(c) <= kMaxCoordinate))
        throw std::invalid_argument("path: every coordinate must be a finite number within "
                                    "+-1e100 m");
  if (lookahead < 0) throw std::invalid_argument("path: lookahead must be >= 0");
  if (!std::isfinite(target_time) || !std::isfinite(target_min))
    throw std::invalid_argument("path: target_time and target_min must be finite numbers");
  arc.assign(points.size(), 0.0);
  for (size_t i = 1; i < points.size(); ++i) {
    double d2 = 0.0;
    for (int k = 0; k < 3; ++k) {
      const double e = points[i][k] - points[i - 1][k];
      d2 += e * e;
    }
    arc[i] = arc[i - 1] + std::sqrt(d2);
  }
}

Vec3 Path::at(double s) const {
  if (points.empty()) return {0.0, 0.0, 0.0};
  if (!(s > 0.0) || points.size() == 1) return points.front();  // NaN too: no index from it
  if (s >= length()) return points.back();
  const size_t i = std::upper_bound(arc.begin(), arc.end(), s) - arc.begin();  // arc[i-1] <= s < arc[i]
  const double len = arc[i] - arc[i - 1];
  const double f = len > 0.0 ? (s - arc[i - 1]) / len : 0.0;
  Vec3 p;
  for (int k = 0; k < 3; ++k) p[k] = points[i - 1][k] + f * (points[i][k] - points[i - 1][k]);
  return p;
}

Vec3 Path::direction(int segment) const {
  const int n = static_cast<int>(points.size()) - 1;
  segment = std::clamp(segment, 0, std::max(0, n - 1));
  Vec3 d{0.0, 0.0, 0.0};
  if (n < 1) return d;
  const double len = arc[segment + 1] - arc[segment];
  if (len <= 0.0) return d;
  for (int k = 0; k < 3; ++k) d[k] = (points[segment + 1][k] - points[segment][k]) / len;
  return d;
}

ClosestPoint closest_point(const Path& path, const double pos[3], int from) {
  ClosestPoint best;
  best.distance = INFINITY;
  const int n = static_cast<int>(path.points.size()) - 1;
  if (n < 1) {
    if (!path.points.empty()) best.point = path.points[0];
    best.distance = 0.0;
    return best;
  }
  from = std::clamp(from, 0, n - 1);
  const int to = std::min(n - 1, from + std::min(path.lookahead, n));  // no int overflow
  for (int i = from; i <= to; ++i) {
    const Vec3& a = path.points[i];
    const Vec3& b = path.points[i + 1];
    const double len = path.arc[i + 1] - path.arc[i];
    double f = 0.0;
    if (len > 0.0) {
      double proj = 0.0;
      for (int k = 0; k < 3; ++k) proj += (pos[k] - a[k]) * (b[k] - a[k]);
      f = std::clamp(proj / (len * len), 0.0, 1.0);
    }
    Vec3 p;
    double d2 = 0.0;
    for (int k = 0; k < 3; ++k) {
      p[k] = a[k] + f * (b[k] - a[k]);
      d2 += (pos[k] - p[k]) * (pos[k] - p[k]);
    }
    const double d = std::sqrt(d2);
    if (d < best.distance) {  // ties keep the earlier segment
      best = {i, path.arc[i] + f * len, d, p};
    }
  }
  return best;
}

Vec3 target_point(const Path& path, const ClosestPoint& closest, double speed) {
  const double ahead = std::max(path.target_min, speed * path.target_time);
  return path.at(std::min(closest.arc + ahead, path.length()));
}

}  // namespace patagia
