// Wall geometries. A wall only answers "how far is the centre of this sphere from my surface, and
// in which direction": the contact law is the grains' own (wall: infinite mass and radius), so
// walls never duplicate force code. Every geometry returns the distance d >= 0 from the sphere
// centre to the closest point of the surface and the unit normal n pointing from that point to the
// centre; the overlap is r - d. Thin walls (plate with hole, disk) are two-sided; the plane is
// one-sided (its normal points into the grains' side).
#pragma once

#include <cmath>
#include <limits>
#include <variant>

#include "silotwin/dem/vec3.hpp"

namespace silotwin::dem {

// Infinite plane through `point` with unit `normal` pointing to the grains.
struct PlaneWall {
  Vec3 point;
  Vec3 normal{0, 0, 1};
};

// Inner surface of a vertical (z-axis) cylinder; grains inside. Between z_min and z_max only (the
// default: infinite); a grain outside that range does not touch it (the end rims are not edges).
struct CylinderWall {
  double center_x = 0, center_y = 0;
  double radius = 0;
  double z_min = -std::numeric_limits<double>::infinity();
  double z_max = std::numeric_limits<double>::infinity();
};

// Horizontal plate at height z with a circular hole (the orifice); infinite outside the hole. The
// hole's rim is a sharp circular edge that grains passing through the orifice touch.
struct PlateWithHoleWall {
  double z = 0;
  double center_x = 0, center_y = 0;
  double hole_radius = 0;
};

// Horizontal disk at height z (the plug, the piston face); its rim is an edge.
struct DiskWall {
  double z = 0;
  double center_x = 0, center_y = 0;
  double radius = 0;
};

using WallGeometry = std::variant<PlaneWall, CylinderWall, PlateWithHoleWall, DiskWall>;

// Distance and normal for each geometry, shifted vertically by dz (walls carried by a body).
struct WallDistance {
  double distance;
  Vec3 normal;
};

namespace detail {
// Distance from p to the horizontal circle of radius `radius` at height z about (cx, cy), given the
// horizontal offset (ox, oy) of p from the centre and its length rho.
inline WallDistance ToRim(const Vec3& p, double z, double ox, double oy, double rho,
                          double radius) {
  double ux = 1.0, uy = 0.0;  // on the axis every rim point is closest: take +x
  if (rho > 0) ux = ox / rho, uy = oy / rho;
  const Vec3 d{ox - radius * ux, oy - radius * uy, p.z - z};
  const double len = Norm(d);
  if (len == 0) return {0.0, {0, 0, 1}};
  return {len, d * (1.0 / len)};
}
inline WallDistance ToSheet(const Vec3& p, double z) {
  const double dz = p.z - z;
  return {std::abs(dz), {0, 0, dz >= 0 ? 1.0 : -1.0}};
}
}  // namespace detail

inline WallDistance Distance(const PlaneWall& w, const Vec3& p, double dz) {
  const Vec3 q = p - Vec3{w.point.x, w.point.y, w.point.z + dz};
  return {Dot(q, w.normal), w.normal};
}
inline WallDistance Distance(const CylinderWall& w, const Vec3& p, double dz) {
  if (p.z < w.z_min + dz || p.z > w.z_max + dz)
    return {std::numeric_limits<double>::infinity(), {0, 0, 1}};
  const double ox = p.x - w.center_x, oy = p.y - w.center_y;
  const double rho = std::sqrt(ox * ox + oy * oy);
  if (rho == 0) return {w.radius, {-1, 0, 0}};
  return {w.radius - rho, {-ox / rho, -oy / rho, 0}};
}
inline WallDistance Distance(const PlateWithHoleWall& w, const Vec3& p, double dz) {
  const double ox = p.x - w.center_x, oy = p.y - w.center_y;
  const double rho = std::sqrt(ox * ox + oy * oy);
  if (rho >= w.hole_radius) return detail::ToSheet(p, w.z + dz);
  return detail::ToRim(p, w.z + dz, ox, oy, rho, w.hole_radius);
}
inline WallDistance Distance(const DiskWall& w, const Vec3& p, double dz) {
  const double ox = p.x - w.center_x, oy = p.y - w.center_y;
  const double rho = std::sqrt(ox * ox + oy * oy);
  if (rho <= w.radius) return detail::ToSheet(p, w.z + dz);
  return detail::ToRim(p, w.z + dz, ox, oy, rho, w.radius);
}

}  // namespace silotwin::dem
