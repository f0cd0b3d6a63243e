// Piecewise-linear 3D paths: closest point (searched a few segments ahead of
// the current one) and the heading-based target point (DESIGN.md §2.6).
#pragma once

#include <vector>

#include "aero.h"

namespace patagia {

// The largest waypoint coordinate the core accepts, m. Within it every square
// and product of the closest-point search (coordinates, and positions MuJoCo
// keeps within 1e10) stays finite; model/paths.py accepts far less (1e6 m).
constexpr double kMaxCoordinate = 1e100;

struct Path {
  std::vector<Vec3> points;      // waypoints, world frame, >= 2
  std::vector<double> arc;       // cumulative arc length at each waypoint
  // set from config.py (stage2.lookahead, target_time, target_min)
  int lookahead = 0;             // segments searched beyond the current one
  double target_time = 0.0;      // tau: target lies |v| * tau ahead ...
  double target_min = 0.0;       // ... but at least this far along the path, m

  // Checks the numbers (throws std::invalid_argument: a coordinate that is
  // not finite or beyond kMaxCoordinate, a negative lookahead, a target
  // setting that is not finite) and fills `arc`; call after setting them all.
  void finalize();
  double length() const { return arc.empty() ? 0.0 : arc.back(); }
  Vec3 at(double s) const;       // point at arc length s (clamped to [0, length])
  Vec3 direction(int segment) const;  // unit direction of a segment
};

struct ClosestPoint {
  int segment = 0;       // segment index of the closest point
  double arc = 0.0;      // its arc length s*
  double distance = 0.0; // distance to it
  Vec3 point{};
};

// Closest point on segments [from, from + lookahead] (clamped to the path).
ClosestPoint closest_point(const Path& path, const double pos[3], int from);

// target = path(min(s* + max(target_min, |v| tau), length))
Vec3 target_point(const Path& path, const ClosestPoint& closest, double speed);

}  // namespace patagia
