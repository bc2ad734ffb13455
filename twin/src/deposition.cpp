#include "silotwin/twin/deposition.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <optional>

#include <fmt/format.h>

#include "random.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::twin {

namespace {

using dem::Vec3;

constexpr double kPi = std::numbers::pi;
constexpr Vec3 kUp{0, 0, 1};
// Rolls (stages) one sphere may take before it is left where it is (it overlaps nothing there).
constexpr int kMaxStages = 64;
// Tolerances relative to the moving sphere's radius: a gap below kTouch is a contact.
constexpr double kTouch = 1e-9;
constexpr double kAngle = 1e-12;  // rad: an event this close behind the start is "now"
// A root within kNearStart (rad) of the start is believed only where the path approaches the
// obstacle faster than kTangent (relative): acos near 1 magnifies rounding to ~1e-8 rad.
constexpr double kNearStart = 1e-6;
constexpr double kTangent = 1e-9;

// What a moving sphere touches.
struct Support {
  enum Kind : std::uint8_t { kGrain, kWall, kBase } kind = kGrain;
  std::uint32_t grain = 0;
  friend bool operator==(const Support&, const Support&) = default;
};

enum class Rest { kMoving, kOnBase, kOnThree, kOnTwo, kStageLimited };

// The sphere being deposited: where it is, what it touches, and the support it just left (not a
// contact to find again at the start of the next roll).
struct Moving {
  Vec3 p;
  double r = 0;
  double reach = 0;  // largest distance of its centre from the axis: tube radius - r
  std::vector<Support> on;
  std::optional<Support> left;
  Rest rest = Rest::kMoving;
};

double Clamp1(double x) { return std::clamp(x, -1.0, 1.0); }

// Contact forces of the supports with normals n[0..k): the multipliers of ez's projection on
// their span (k = 1, 2) or of its decomposition (k = 3; empty if the normals are coplanar). A
// negative multiplier is a contact that would pull: the sphere leaves it.
std::optional<std::array<double, 3>> Multipliers(std::span<const Vec3> n) {
  if (n.size() == 1) return std::array<double, 3>{n[0].z, 0, 0};
  if (n.size() == 2) {
    const double g = dem::Dot(n[0], n[1]), det = 1 - g * g;
    if (det < 1e-14) return std::nullopt;
    return std::array<double, 3>{(n[0].z - g * n[1].z) / det, (n[1].z - g * n[0].z) / det, 0};
  }
  const double det = dem::Dot(n[0], dem::Cross(n[1], n[2]));
  if (std::abs(det) < 1e-12) return std::nullopt;
  // Cramer's rule for [n0 n1 n2] lambda = ez.
  return std::array<double, 3>{dem::Dot(kUp, dem::Cross(n[1], n[2])) / det,
                               dem::Dot(n[0], dem::Cross(kUp, n[2])) / det,
                               dem::Dot(n[0], dem::Cross(n[1], kUp)) / det};
}

class Depositor {
 public:
  Depositor(double tube_radius, double max_radius, std::uint64_t seed)
      : R_(tube_radius),
        rmax_(max_radius),
        h_(2 * max_radius),
        side_(std::max(1, static_cast<int>(std::ceil(2 * tube_radius / h_)))),
        rng_(seed) {}

  Rest place(double r, Vec3& centre) {
    Moving m;
    m.r = r;
    m.reach = R_ - r;
    do {  // uniform over the disk the centre may occupy
      m.p.x = m.reach * (2 * Uniform(rng_) - 1);
      m.p.y = m.reach * (2 * Uniform(rng_) - 1);
    } while (m.p.x * m.p.x + m.p.y * m.p.y > m.reach * m.reach);
    m.p.z = top_ + r;
    for (int stage = 0; stage < kMaxStages && m.rest == Rest::kMoving; ++stage) step(m);
    if (m.rest == Rest::kMoving) m.rest = Rest::kStageLimited;
    add(m.p, r);
    centre = m.p;
    return m.rest;
  }

 private:
  void step(Moving& m) {
    if (m.p.z <= m.r * (1 + kTouch)) {  // a roll may end on the base as it ends on something else
      m.rest = Rest::kOnBase;
      return;
    }
    const auto grains = std::count_if(m.on.begin(), m.on.end(),
                                      [](const Support& s) { return s.kind == Support::kGrain; });
    if (m.on.size() == 3) return on_three(m);
    if (m.on.size() == 2) return grains == 2 ? roll_on_two(m) : roll_along_wall(m);
    if (m.on.size() == 1 && grains == 1) return roll_on_one(m);
    fall(m);  // nothing under it, or only the wall beside it
  }

  // ---- the grid of placed spheres: cubic cells of the largest diameter ----
  int cell_of(double x) const {
    return std::clamp(static_cast<int>(std::floor((x + R_) / h_)), 0, side_ - 1);
  }
  int layers() const { return static_cast<int>(cells_.size() / (side_ * side_)); }
  template <typename F>
  void for_each_near(const Vec3& c, double reach, F&& f) const {
    const int x0 = cell_of(c.x - reach), x1 = cell_of(c.x + reach);
    const int y0 = cell_of(c.y - reach), y1 = cell_of(c.y + reach);
    const int z0 = std::max(0, static_cast<int>(std::floor((c.z - reach) / h_)));
    const int z1 = std::min(layers() - 1, static_cast<int>(std::floor((c.z + reach) / h_)));
    for (int iz = z0; iz <= z1; ++iz) for_layer(iz, x0, x1, y0, y1, f);
  }
  template <typename F>
  void for_layer(int iz, int x0, int x1, int y0, int y1, F&& f) const {
    for (int iy = y0; iy <= y1; ++iy)
      for (int ix = x0; ix <= x1; ++ix)
        for (std::uint32_t j : cells_[static_cast<std::size_t>((iz * side_ + iy) * side_ + ix)])
          f(j);
  }
  void add(const Vec3& p, double r) {
    const int iz = std::max(0, static_cast<int>(std::floor(p.z / h_)));
    if (iz >= layers()) cells_.resize(static_cast<std::size_t>((iz + 1) * side_ * side_));
    cells_[static_cast<std::size_t>((iz * side_ + cell_of(p.y)) * side_ + cell_of(p.x))].push_back(
        static_cast<std::uint32_t>(c_.size()));
    c_.push_back(p);
    r_.push_back(r);
    top_ = std::max(top_, p.z + r);
  }

  // A support the sphere holds on to is no obstacle; the one it just left is none either while it
  // stays in touch (it moves away from it: a support is left because its contact would pull).
  static bool supporting(const Moving& m, std::uint32_t j) {
    return std::find(m.on.begin(), m.on.end(), Support{Support::kGrain, j}) != m.on.end();
  }
  static bool excluded(const Moving& m, std::uint32_t j) {
    return supporting(m, j) || (m.left && *m.left == Support{Support::kGrain, j});
  }
  Vec3 normal(const Moving& m, const Support& s) const {
    if (s.kind == Support::kBase) return kUp;
    if (s.kind == Support::kWall) {
      const double rho = std::hypot(m.p.x, m.p.y);
      return {-m.p.x / rho, -m.p.y / rho, 0};
    }
    const Vec3 d = m.p - c_[s.grain];
    return d * (1 / dem::Norm(d));
  }
  std::optional<std::array<double, 3>> forces(const Moving& m) const {
    std::array<Vec3, 3> n;
    for (std::size_t i = 0; i < m.on.size(); ++i) n[i] = normal(m, m.on[i]);
    return Multipliers(std::span<const Vec3>(n.data(), m.on.size()));
  }
  // Leaves the support at `index` of m.on (its contact would pull).
  static void leave(Moving& m, std::size_t index) {
    m.left = m.on[index];
    m.on.erase(m.on.begin() + static_cast<std::ptrdiff_t>(index));
  }
  // The random direction of a sphere balanced on an unstable top.
  Vec3 random_horizontal() {
    const double a = 2 * kPi * Uniform(rng_);
    return {std::cos(a), std::sin(a), 0};
  }

  // ---- free fall: straight down to the highest grain under it, or the base ----
  void fall(Moving& m) {
    double best = m.r;
    std::optional<std::uint32_t> hit;
    const double reach = m.r + rmax_;
    const int x0 = cell_of(m.p.x - reach), x1 = cell_of(m.p.x + reach);
    const int y0 = cell_of(m.p.y - reach), y1 = cell_of(m.p.y + reach);
    for (int iz = std::min(layers() - 1, static_cast<int>(std::floor(m.p.z / h_))); iz >= 0; --iz) {
      // A grain centred in this layer or below touches at most r + rmax above the layer's top.
      if ((iz + 1) * h_ + reach <= best) break;
      for_layer(iz, x0, x1, y0, y1, [&](std::uint32_t j) {
        if (excluded(m, j)) return;
        const double dx = m.p.x - c_[j].x, dy = m.p.y - c_[j].y, rr = m.r + r_[j];
        const double d2 = dx * dx + dy * dy;
        if (d2 >= rr * rr) return;
        const double half = std::sqrt(rr * rr - d2);
        // Only a grain below the sphere's centre is in its way down (one beside it is not).
        if (c_[j].z >= m.p.z - kTouch * m.r) return;
        const double z = std::min(m.p.z, c_[j].z + half);
        if (z > best) best = z, hit = j;
      });
    }
    m.p.z = best;
    m.left.reset();
    m.on.clear();
    if (!hit) {
      m.rest = Rest::kOnBase;
      return;
    }
    m.on.push_back({Support::kGrain, *hit});
    // Already against the wall (it fell along it): the wall is a support from the start.
    if (std::hypot(m.p.x, m.p.y) >= m.reach * (1 - kTouch)) m.on.push_back({Support::kWall, 0});
  }

  // ---- rolling down a meridian of one grain A, to the equator at most ----
  void roll_on_one(Moving& m) {
    const std::uint32_t a = m.on[0].grain;
    const Vec3 ca = c_[a];
    const double rho = m.r + r_[a];
    const Vec3 d = m.p - ca;
    const double dxy = std::hypot(d.x, d.y);
    const Vec3 u = dxy > kTouch * rho ? Vec3{d.x / dxy, d.y / dxy, 0} : random_horizontal();
    const double theta0 = std::atan2(dxy, d.z);
    if (theta0 >= kPi / 2) {  // beside or under A already: it falls
      m.left = m.on[0];
      m.on.clear();
      return;
    }
    double best = kPi / 2;
    Support event{Support::kBase, 0};
    bool found = false;
    auto consider = [&](double theta, Support s) {
      if (theta >= theta0 - kAngle && theta < best)
        best = std::max(theta, theta0), event = s, found = true;
    };
    // The base: ca.z + rho cos(theta) = r.
    if (const double cb = (m.r - ca.z) / rho; std::abs(cb) <= 1)
      consider(std::acos(cb), {Support::kBase, 0});
    // The wall: |ca_xy + rho sin(theta) u| = reach, the root where the centre leaves the disk.
    {
      const double k = ca.x * u.x + ca.y * u.y, c2 = ca.x * ca.x + ca.y * ca.y;
      const double disc = k * k - (c2 - m.reach * m.reach);
      if (disc >= 0) {
        const double s = (-k + std::sqrt(disc)) / rho;
        if (s >= std::sin(theta0) - kAngle && s <= 1)
          consider(std::asin(std::clamp(s, 0.0, 1.0)), {Support::kWall, 0});
      }
    }
    // Grains: |ca + rho (sin u + cos ez) - cb| = r + rb, i.e. g(theta) = (u.w) sin + w_z cos = c,
    // reached while g rises towards its maximum at phi.
    for_each_near(ca, rho + m.r + rmax_, [&](std::uint32_t b) {
      if (b == a) return;  // a grain just left recedes: its approach root lies ahead, if any
      const Vec3 w = c_[b] - ca;
      const double rb = m.r + r_[b];
      const double ga = u.x * w.x + u.y * w.y, gb = w.z, amp = std::hypot(ga, gb);
      const double c = (rho * rho + dem::Norm2(w) - rb * rb) / (2 * rho);
      if (amp <= 0 || c > amp) return;
      const double theta = std::atan2(ga, gb) - std::acos(Clamp1(c / amp));
      // A root at the start counts only if the sphere moves towards B there: where it left B
      // the two paths are tangent and rounding puts the root on either side.
      const double rising = ga * std::cos(theta0) - gb * std::sin(theta0);
      if (theta - theta0 < kNearStart && rising <= kTangent * amp) return;
      consider(theta, {Support::kGrain, b});
    });
    m.p = ca + rho * (std::sin(best) * u + std::cos(best) * kUp);
    if (!found) {  // over the equator: it falls past A, a hair outside it
      m.p += 1e-9 * rho * u;
      m.left = m.on[0];
      m.on.clear();
      return;
    }
    arrive(m, event);
  }

  // ---- rolling around the axis through two grains A, B ----
  void roll_on_two(Moving& m) {
    const auto f = forces(m);
    if (!f || (*f)[0] < 0 || (*f)[1] < 0) {
      leave(m, f && (*f)[1] < (*f)[0] ? 1 : 0);
      return;
    }
    const Vec3 ca = c_[m.on[0].grain], cb = c_[m.on[1].grain];
    const double ra = m.r + r_[m.on[0].grain], rb = m.r + r_[m.on[1].grain];
    const double L = dem::Norm(cb - ca);
    const Vec3 n = (cb - ca) * (1 / L);
    const Vec3 q = ca + n * ((ra * ra - rb * rb + L * L) / (2 * L));  // the circle's centre
    const double s = std::sqrt(std::max(0.0, ra * ra - dem::Norm2(q - ca)));
    Vec3 e1 = m.p - q;
    e1 = e1 * (1 / dem::Norm(e1));
    Vec3 e2 = dem::Cross(n, e1);
    if (e2.z > 0 || (e2.z == 0 && Uniform(rng_) < 0.5)) e2 = -e2;  // +phi goes down
    // Height along the circle: V(phi) = e1z cos + e2z sin = M cos(phi - phi0), lowest at phi0 + pi.
    const double M = std::hypot(e1.z, e2.z);
    double phi0 = std::atan2(e2.z, e1.z);  // in [-pi, 0]: e2.z <= 0
    if (phi0 > 0) phi0 -= 2 * kPi;         // atan2(+0, negative) = pi: at the lowest point
    auto V = [&](double phi) { return e1.z * std::cos(phi) + e2.z * std::sin(phi); };
    auto phi_at = [&](double v) { return phi0 + std::acos(Clamp1(v / M)); };
    double end = M > 0 ? phi0 + kPi : 0;  // a vertical axis: a horizontal circle, nowhere lower
    enum { kLowest, kLeaveA, kLeaveB, kContact } what = kLowest;
    Support event{};
    // The forces: [alpha_A alpha_B; beta_A beta_B] (lambda_A, lambda_B) = (n.ez, V), alpha the
    // normals' parts along the axis, beta across it; each is linear in V and turns tensile once.
    const double alpha_a = dem::Dot(q - ca, n) / ra, alpha_b = dem::Dot(q - cb, n) / rb;
    const double beta_a = s / ra, beta_b = s / rb, det = alpha_a * beta_b - alpha_b * beta_a;
    auto lambda_a = [&](double v) { return (n.z * beta_b - alpha_b * v) / det; };
    auto lambda_b = [&](double v) { return (alpha_a * v - n.z * beta_a) / det; };
    if (M > 0 && std::abs(det) > 1e-14) {
      const double v_end = V(end);
      if (lambda_a(v_end) < 0 && alpha_b != 0)
        if (const double p = phi_at(n.z * beta_b / alpha_b); p < end) end = p, what = kLeaveA;
      if (lambda_b(v_end) < 0 && alpha_a != 0)
        if (const double p = phi_at(n.z * beta_a / alpha_a); p < end) end = p, what = kLeaveB;
    }
    auto consider = [&](double phi, Support sup) {
      if (phi >= -kAngle && phi < end) end = std::max(phi, 0.0), what = kContact, event = sup;
    };
    // Third grains C: |q + s v(phi) - cc| = r + rc, i.e. v(phi).k = c with k = q - cc, reached
    // while v.k falls.
    for_each_near(q, s + m.r + rmax_, [&](std::uint32_t c) {
      if (supporting(m, c)) return;
      const Vec3 k = q - c_[c];
      const double rc = m.r + r_[c];
      const double ka = dem::Dot(e1, k), kb = dem::Dot(e2, k), amp = std::hypot(ka, kb);
      const double target = (rc * rc - dem::Norm2(k) - s * s) / (2 * s);
      if (amp <= 0 || std::abs(target) > amp) return;
      double phi = std::remainder(std::atan2(kb, ka) + std::acos(Clamp1(target / amp)), 2 * kPi);
      if (phi < -kAngle) phi += 2 * kPi;
      if (phi < kNearStart && kb >= -kTangent * amp) return;  // not approaching at the start
      consider(phi, {Support::kGrain, c});
    });
    if (M > 0)  // the base: q.z + s V(phi) = r
      if (const double v = (m.r - q.z) / s; v <= V(0) && v >= -M)
        consider(phi_at(v), {Support::kBase, 0});
    if (std::hypot(q.x, q.y) + s > m.reach * (1 - kTouch)) {  // the wall, found numerically
      auto out = [&](double phi) {
        const Vec3 p = q + s * (std::cos(phi) * e1 + std::sin(phi) * e2);
        return std::hypot(p.x, p.y) - m.reach;
      };
      if (const auto phi = FirstRoot(out, 0, end)) consider(*phi, {Support::kWall, 0});
    }
    m.p = q + s * (std::cos(end) * e1 + std::sin(end) * e2);
    switch (what) {
      case kLowest:
        m.rest = Rest::kOnTwo;
        return;
      case kLeaveA:
      case kLeaveB:
        leave(m, what == kLeaveA ? 0 : 1);
        return;
      case kContact:
        return arrive(m, event);
    }
  }

  // The first t in (a, b] where f, negative at a, is >= 0 (sampled, then bisected).
  template <typename F>
  static std::optional<double> FirstRoot(F&& f, double a, double b) {
    constexpr int kSamples = 48;
    double lo = a;
    for (int i = 1; i <= kSamples; ++i) {
      double hi = a + (b - a) * i / kSamples;
      if (f(hi) >= 0) {
        for (int k = 0; k < 60; ++k) {
          const double mid = 0.5 * (lo + hi);
          (f(mid) >= 0 ? hi : lo) = mid;
        }
        return hi;
      }
      lo = hi;
    }
    return std::nullopt;
  }

  // ---- sliding down the wall over one grain A: the curve |p - ca| = r + ra, |p_xy| = reach ----
  enum class WallRoll { kFree, kOverlap, kWallPulls, kGrainPulls };
  WallRoll wall_roll_state(const Moving& m, std::size_t ia) const {
    if (nearest(m, false).first < -kTouch * 0.1 * m.r) return WallRoll::kOverlap;
    const auto f = forces(m);
    if (!f) return WallRoll::kGrainPulls;  // both normals horizontal: A's equator
    if ((*f)[ia] < 0 || (*f)[1 - ia] < 0)
      return (*f)[1 - ia] < (*f)[ia] ? WallRoll::kWallPulls : WallRoll::kGrainPulls;
    return WallRoll::kFree;
  }
  // Acts on a pulling support: the wall pulls, roll on A alone; A pulls, fall along the wall.
  static void leave_pulling(Moving& m, std::size_t ia, WallRoll state) {
    if (state == WallRoll::kWallPulls) return leave(m, 1 - ia);
    m.left = m.on[ia];
    m.on.clear();
  }
  void roll_along_wall(Moving& m) {
    const std::size_t ia = m.on[0].kind == Support::kGrain ? 0 : 1;
    if (const WallRoll s = wall_roll_state(m, ia);
        s == WallRoll::kWallPulls || s == WallRoll::kGrainPulls)
      return leave_pulling(m, ia, s);
    const std::uint32_t a = m.on[ia].grain;
    const Vec3 ca = c_[a];
    const double rho = m.r + r_[a], rc = m.reach, ra = std::hypot(ca.x, ca.y);
    const double psi_a = std::atan2(ca.y, ca.x);
    const double delta = std::remainder(std::atan2(m.p.y, m.p.x) - psi_a, 2 * kPi);
    const double sigma = delta > kAngle ? 1 : delta < -kAngle ? -1 : (Uniform(rng_) < 0.5 ? 1 : -1);
    // t = |psi - psi_a| grows downwards; the curve ends at A's equator (|p_xy - ca_xy| = rho), or
    // wraps round to the far side of the tube, its lowest point, in a tube narrower than 2 rho.
    const double cos_end = ra > 0 ? (rc * rc + ra * ra - rho * rho) / (2 * rc * ra) : 2;
    const bool to_equator = std::abs(cos_end) <= 1;
    const double t_end = to_equator ? std::acos(cos_end) : cos_end < -1 ? kPi : std::abs(delta);
    auto d2 = [&](double t) { return rc * rc + ra * ra - 2 * rc * ra * std::cos(t); };
    auto point = [&](double t) {
      const double psi = psi_a + sigma * t;
      return Vec3{rc * std::cos(psi), rc * std::sin(psi),
                  ca.z + std::sqrt(std::max(0.0, rho * rho - d2(t)))};
    };
    double t = std::abs(delta);
    for (int it = 0; it < 100000 && t < t_end; ++it) {
      // Sphere tracing: a step no longer than the gap to anything it could hit.
      const auto [gap, hit] = nearest(m, true);
      if (gap < kTouch * m.r) return arrive(m, hit);
      const double dz = rc * ra * std::sin(t) / std::sqrt(std::max(1e-300, rho * rho - d2(t)));
      const double t_new = std::min(t_end, t + std::min(gap, 0.25 * m.r) / std::hypot(rc, dz));
      m.p = point(t_new);
      if (wall_roll_state(m, ia) == WallRoll::kFree) {
        t = t_new;
        m.left.reset();  // clear of it now: an obstacle like any other
        continue;
      }
      // Something happened within the step: find where, then act on it.
      double lo = t, hi = t_new;
      for (int k = 0; k < 60; ++k) {
        const double mid = 0.5 * (lo + hi);
        m.p = point(mid);
        (wall_roll_state(m, ia) == WallRoll::kFree ? lo : hi) = mid;
      }
      m.p = point(hi);
      const WallRoll s = wall_roll_state(m, ia);
      if (s != WallRoll::kOverlap) return leave_pulling(m, ia, s);
      m.p = point(lo);
      return arrive(m, nearest(m, false).second);
    }
    if (!to_equator) {
      m.rest = Rest::kOnTwo;
      return;
    }
    m.left = m.on[ia];  // past A's equator: it falls along the wall
    m.on.clear();
  }

  // The nearest thing the sphere could hit besides its supports: (gap, what). The support just
  // left, still in touch at the start of a roll, does not limit the step but does count as an
  // overlap if the path curves back into it.
  std::pair<double, Support> nearest(const Moving& m, bool ignore_left) const {
    std::pair<double, Support> best{m.p.z - m.r, {Support::kBase, 0}};
    for_each_near(m.p, m.r + rmax_ + h_, [&](std::uint32_t j) {
      if (ignore_left ? excluded(m, j) : supporting(m, j)) return;
      const double gap = dem::Norm(m.p - c_[j]) - m.r - r_[j];
      if (gap < best.first) best = {gap, {Support::kGrain, j}};
    });
    return best;
  }
  void arrive(Moving& m, Support what) {
    if (what.kind == Support::kBase) {
      m.rest = Rest::kOnBase;
      return;
    }
    m.left.reset();
    m.on.push_back(what);
  }

  // ---- three supports: at rest if they hold gravity in their cone, else leave the one that pulls
  void on_three(Moving& m) {
    const auto f = forces(m);
    if (!f) {  // coplanar normals: no cone; let the oldest go
      leave(m, 0);
      return;
    }
    const auto weakest =
        static_cast<std::size_t>(std::min_element(f->begin(), f->end()) - f->begin());
    if ((*f)[weakest] >= 0) {
      m.rest = Rest::kOnThree;
      return;
    }
    leave(m, weakest);
  }

  double R_, rmax_, h_;
  int side_;
  std::uint64_t rng_;
  double top_ = 0;
  std::vector<Vec3> c_;
  std::vector<double> r_;
  std::vector<std::vector<std::uint32_t>> cells_;  // (layer, y, x), layers added as it grows
};

}  // namespace

std::vector<dem::PackedSphere> DepositSpheres(double tube_radius_m, std::span<const double> radii_m,
                                              std::uint64_t seed, DepositionStats* stats) {
  const double rmax = radii_m.empty() ? 0 : *std::max_element(radii_m.begin(), radii_m.end());
  if (radii_m.empty()) return {};
  if (rmax >= tube_radius_m || *std::min_element(radii_m.begin(), radii_m.end()) <= 0)
    throw InputError(
        fmt::format("deposition: radii must be in (0, {:g}) m (the tube's), got up to {:g}",
                    tube_radius_m, rmax));
  Depositor d(tube_radius_m, rmax, seed);
  std::vector<dem::PackedSphere> out;
  out.reserve(radii_m.size());
  DepositionStats st;
  for (double r : radii_m) {
    Vec3 c;
    switch (d.place(r, c)) {
      case Rest::kOnBase:
        ++st.on_base;
        break;
      case Rest::kOnThree:
        ++st.on_three;
        break;
      case Rest::kOnTwo:
        ++st.on_two;
        break;
      default:
        ++st.stage_limited;
    }
    out.push_back({c, r});
  }
  if (stats) *stats = st;
  return out;
}

}  // namespace silotwin::twin
