// Contact forces: grain pairs and grain-wall contacts through the one contact law
// (contact_law.hpp), vectorised across contacts, for every variant of the law.
//
// Each thread owns a chunk of grains (neighbour_list.cpp): it computes the pairs of its rows and
// the wall contacts of its grains. Contacts are collected branch-free into batches of kLanes:
// a filter pass keeps the touching pairs (and, so that their springs are cleared and, with the
// exact tally, their last step's work is booked, those that just ended); their state is gathered
// into arrays, the law runs over the batch as one SIMD loop, and the forces are scattered back in
// list order, so sums are reproducible for a given thread count. Forces on grains of a later chunk
// go to the thread's ghost buffer; after one barrier each thread adds the ghosts that fall in its
// chunk, in thread order, and kicks its grains.
#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <type_traits>
#include <variant>

#include "contact_law.hpp"
#include "engine_impl.hpp"

namespace silotwin::dem {

namespace {

// One compiled variant of the law.
template <class RollingT, class TallyT, class RealT, bool kMixedT>
struct Variant {
  using Rolling = RollingT;
  using Tally = TallyT;
  using Real = RealT;
  static constexpr bool kMixed = kMixedT;
};

struct BatchParams {
  double dt_history, dt, overlap_fraction;
};

// What a pass over a list adds up: the watchdog's overlap excess and the tallies.
struct BatchSums {
  double excess = -std::numeric_limits<double>::infinity();
  law::LaneTally tally;
  std::array<double, 9> stress{};
};

template <class V>
law::Coefficients LaneCoefficients(const ContactBatch& b, std::uint32_t m,
                                   const law::Coefficients& c0) {
  if constexpr (V::kMixed)
    return {b.kn[m], b.kt[m], b.gn[m], b.gt[m], b.mu[m], b.mur[m]};
  else
    return c0;
}

// The law over a batch, as one loop that GCC vectorises (a free function: captured references
// would keep it from hoisting the constants). Not `#pragma omp simd`: OpenMP's lowering turns the
// law's structs into per-lane arrays in memory before they are inlined, and the loop then stays
// scalar; plain auto-vectorisation (the batch's arrays do not overlap: ivdep; the selects need
// -fno-trapping-math, see dem/CMakeLists.txt) sees only registers. Sums are not reduced here: each
// lane adds its share to the batch's accumulator of its lane slot (element-wise, so it
// vectorises without reordering a sum), and Collect adds the slots up in order at the end of the
// pass: the sums do not depend on the vector width. kWall: grain-wall contacts (normal and
// overlap given; the partner has infinite radius and mass).
template <class V, bool kWall>
void RunBatch(ContactBatch& b, std::uint32_t count, const law::Coefficients& c0_in,
              const BatchParams& prm_in) {
  using Tally = typename V::Tally;
  const law::Coefficients c0 = c0_in;  // locals: the batch's stores cannot alias them
  const BatchParams prm = prm_in;
#pragma GCC ivdep
  for (std::uint32_t m = 0; m < count; ++m) {
    const law::Coefficients c = LaneCoefficients<V>(b, m, c0);
    const double ri = b.ri[m];
    law::Contact k;
    double rmin;
    if constexpr (kWall) {
      k.n = {b.dx[m], b.dy[m], b.dz[m]};
      k.delta = b.delta[m];
      k.reff = ri;
      rmin = ri;
    } else {
      const double rj = b.rj[m];
      const double r = std::sqrt(b.dx[m] * b.dx[m] + b.dy[m] * b.dy[m] + b.dz[m] * b.dz[m]);
      k.n = Vec3{b.dx[m], b.dy[m], b.dz[m]} * (1.0 / r);
      k.delta = ri + rj - r;
      k.reff = ri * rj / (ri + rj);
      rmin = std::min(ri, rj);
    }
    k.meff = 1.0 / b.im[m];
    k.vr = {b.vx[m], b.vy[m], b.vz[m]};
    k.w_sum = {b.wx[m], b.wy[m], b.wz[m]};
    if constexpr (V::Rolling::kOn) k.w_rel = {b.qx[m], b.qy[m], b.qz[m]};
    const Vec3 spring_before{b.sx[m], b.sy[m], b.sz[m]};
    const law::Parts p =
        law::Evaluate<typename V::Rolling, typename V::Real>(c, k, spring_before, prm.dt_history);
    const double excess = p.touching ? k.delta - prm.overlap_fraction * rmin
                                     : -std::numeric_limits<double>::infinity();
    b.acc_excess[m] = std::max(b.acc_excess[m], excess);
    b.sx[m] = p.spring.x, b.sy[m] = p.spring.y, b.sz[m] = p.spring.z;
    b.fx[m] = p.force.x, b.fy[m] = p.force.y, b.fz[m] = p.force.z;
    b.lx[m] = p.lever.x, b.ly[m] = p.lever.y, b.lz[m] = p.lever.z;
    if constexpr (V::Rolling::kOn)
      b.rx[m] = p.rolling.x, b.ry[m] = p.rolling.y, b.rz[m] = p.rolling.z;
    if constexpr (Tally::kOn) {
      law::LaneTally t;
      if constexpr (Tally::kExact) {
        law::Before before;
        double delta_before;
        if constexpr (kWall) {
          before.n = {b.ox[m], b.oy[m], b.oz[m]};
          delta_before = b.odelta[m];
        } else {
          const Vec3 d = Vec3{b.dx[m], b.dy[m], b.dz[m]} - k.vr * prm.dt;
          const double r = std::sqrt(Norm2(d));
          before.n = d * (1.0 / r);
          delta_before = ri + b.rj[m] - r;
        }
        before.kt = c.kt * std::sqrt(k.reff * std::max(delta_before, 0.0));
        before.spring = spring_before;
        before.fn_damping = b.mfn[m];
        before.ft_damping = {b.mfx[m], b.mfy[m], b.mfz[m]};
        if constexpr (V::Rolling::kOn) before.rolling = {b.mrx[m], b.mry[m], b.mrz[m]};
        t = law::ExactTally::Of(p, k, before, prm.dt);
        b.mfn[m] = p.fn_damping;
        b.mfx[m] = p.ft_damping.x, b.mfy[m] = p.ft_damping.y, b.mfz[m] = p.ft_damping.z;
        if constexpr (V::Rolling::kOn)
          b.mrx[m] = p.rolling.x, b.mry[m] = p.rolling.y, b.mrz[m] = p.rolling.z;
      } else {
        t = Tally::Of(p, k, prm.dt);
      }
      b.acc[0][m] += t.normal, b.acc[1][m] += t.tangential, b.acc[2][m] += t.sliding;
      b.acc[3][m] += t.spring, b.acc[4][m] += t.rolling;
      b.acc[5][m] += t.elastic_normal, b.acc[6][m] += t.elastic_tangential;
      // Stress: the lever from the contact point to the centre of each grain in the region.
      double arm;
      if constexpr (kWall)
        arm = b.in_i[m] * (ri - k.delta);
      else
        arm = b.in_i[m] * (ri - 0.5 * k.delta) + b.in_j[m] * (b.rj[m] - 0.5 * k.delta);
      const Vec3 an = k.n * (p.touching ? arm : 0.0);
      b.acc[7][m] += an.x * p.force.x, b.acc[8][m] += an.x * p.force.y;
      b.acc[9][m] += an.x * p.force.z, b.acc[10][m] += an.y * p.force.x;
      b.acc[11][m] += an.y * p.force.y, b.acc[12][m] += an.y * p.force.z;
      b.acc[13][m] += an.z * p.force.x, b.acc[14][m] += an.z * p.force.y;
      b.acc[15][m] += an.z * p.force.z;
    }
  }
}

// The accumulators' slots, added up in order, then cleared for the next pass.
void Collect(ContactBatch& b, bool tallies, BatchSums& sums) {
  for (std::uint32_t m = 0; m < kLanes; ++m) sums.excess = std::max(sums.excess, b.acc_excess[m]);
  std::fill(std::begin(b.acc_excess), std::end(b.acc_excess),
            -std::numeric_limits<double>::infinity());
  if (!tallies) return;
  double total[ContactBatch::kSums] = {};
  for (std::size_t q = 0; q < ContactBatch::kSums; ++q) {
    for (std::uint32_t m = 0; m < kLanes; ++m) total[q] += b.acc[q][m];
    std::fill(std::begin(b.acc[q]), std::end(b.acc[q]), 0.0);
  }
  law::LaneTally& t = sums.tally;
  t.normal += total[0], t.tangential += total[1], t.sliding += total[2], t.spring += total[3];
  t.rolling += total[4], t.elastic_normal += total[5], t.elastic_tangential += total[6];
  for (std::size_t a = 0; a < 9; ++a) sums.stress[a] += total[7 + a];
}

// A batch's tallies into a thread's sums: grain-grain or grain-wall.
void Book(const BatchSums& sums, bool wall, Tallies& t) {
  const law::LaneTally& l = sums.tally;
  (wall ? t.wall_dissipated_normal_J : t.dissipated_normal_J) += l.normal;
  (wall ? t.wall_dissipated_tangential_J : t.dissipated_tangential_J) += l.tangential;
  (wall ? t.wall_dissipated_sliding_J : t.dissipated_sliding_J) += l.sliding;
  (wall ? t.wall_dissipated_spring_J : t.dissipated_spring_J) += l.spring;
  (wall ? t.wall_dissipated_rolling_J : t.dissipated_rolling_J) += l.rolling;
  t.elastic_normal_J += l.elastic_normal;
  t.elastic_tangential_J += l.elastic_tangential;
  for (std::size_t a = 0; a < 9; ++a) t.stress_sum[a] += sums.stress[a];
}

// Spring and kept force parts of list slot k, into lane m of a batch, and back.
template <class V>
struct HistoryAccess {
  using Real = typename V::Real;
  using Spring = std::conditional_t<std::is_same_v<Real, float>, Vec3f, Vec3>;
  Spring* __restrict spring;
  ContactMemory* __restrict memory;
  RollingMemory* __restrict rolling;

  explicit HistoryAccess(History& h)
      : spring(h.spring.data<Real>()), memory(h.memory.data()), rolling(h.rolling_memory.data()) {}

  // A contact not touching now still needs a lane if it holds history: its spring is cleared
  // and, with the exact tally, its last step's work is booked. Branch-free (1 if any component
  // is nonzero; -0 counts as zero): the filter runs over every listed pair.
  std::uint32_t holds(std::uint32_t k) const {
    const Spring& s = spring[k];
    using Bits = std::conditional_t<std::is_same_v<Real, float>, std::uint32_t, std::uint64_t>;
    Bits any = std::bit_cast<Bits>(s.x) | std::bit_cast<Bits>(s.y) | std::bit_cast<Bits>(s.z);
    if constexpr (V::Tally::kExact) {
      const ContactMemory& c = memory[k];
      const auto m = std::bit_cast<std::uint32_t>(c.fn_damping) |
                     std::bit_cast<std::uint32_t>(c.ft_damping[0]) |
                     std::bit_cast<std::uint32_t>(c.ft_damping[1]) |
                     std::bit_cast<std::uint32_t>(c.ft_damping[2]);
      any |= static_cast<Bits>(m) << (8 * sizeof(Bits) - 32);
    }
    return static_cast<std::uint32_t>((any << 1) != 0);
  }
  void gather(ContactBatch& b, std::uint32_t m, std::uint32_t k) const {
    const Spring& s = spring[k];
    b.sx[m] = s.x, b.sy[m] = s.y, b.sz[m] = s.z;
    if constexpr (V::Tally::kExact) {
      const ContactMemory& c = memory[k];
      b.mfn[m] = c.fn_damping;
      b.mfx[m] = c.ft_damping[0], b.mfy[m] = c.ft_damping[1], b.mfz[m] = c.ft_damping[2];
      if constexpr (V::Rolling::kOn) {
        const RollingMemory& r = rolling[k];
        b.mrx[m] = r[0], b.mry[m] = r[1], b.mrz[m] = r[2];
      }
    }
  }
  void scatter(const ContactBatch& b, std::uint32_t m, std::uint32_t k) const {
    spring[k] = {static_cast<Real>(b.sx[m]), static_cast<Real>(b.sy[m]),
                 static_cast<Real>(b.sz[m])};
    if constexpr (V::Tally::kExact) {
      memory[k] = {static_cast<float>(b.mfn[m]),
                   {static_cast<float>(b.mfx[m]), static_cast<float>(b.mfy[m]),
                    static_cast<float>(b.mfz[m])}};
      if constexpr (V::Rolling::kOn)
        rolling[k] = {static_cast<RollingMemory::value_type>(b.mrx[m]),
                      static_cast<RollingMemory::value_type>(b.mry[m]),
                      static_cast<RollingMemory::value_type>(b.mrz[m])};
    }
  }
};

template <class V>
void GatherCoefficients(ContactBatch& b, std::uint32_t m, const ContactConstants& c) {
  if constexpr (V::kMixed) {
    b.kn[m] = c.kn_coef, b.kt[m] = c.kt_coef, b.gn[m] = c.gn_coef, b.gt[m] = c.gt_coef;
    b.mu[m] = c.friction, b.mur[m] = c.rolling_friction;
  }
}

template <class T>
void Add(T& sum, const T& part) {
  if constexpr (std::is_same_v<T, double>) {
    sum += part;
  } else {
    for (std::size_t a = 0; a < sum.size(); ++a) sum[a] += part[a];
  }
}

}  // namespace

// ------------------------------------------------------------------------------------------------
// Grain pairs

template <class V>
void Engine::Impl::pair_forces(int t, double dt_history) {
  const std::uint32_t begin = chunk[static_cast<std::size_t>(t)];
  const std::uint32_t end = chunk[static_cast<std::size_t>(t) + 1];
  ThreadScratch& s = scratch[static_cast<std::size_t>(t)];
  ContactBatch& b = s.batch.front();
  Vec3* __restrict fo = f.data();
  Vec3* __restrict to = torque.data();
  Vec3* __restrict gf = s.ghost_force.data();
  Vec3* __restrict gt = s.ghost_torque.data();
  const Vec3* __restrict xp = x.data();
  const Vec3* __restrict vp = v.data();
  const Vec3* __restrict wp = w.data();
  const double* __restrict rp = radius.data();
  const double* __restrict imp = inv_mass.data();
  const std::uint32_t* __restrict nb = neighbour.data();
  const std::uint32_t* __restrict rs = row_start.data();
  const HistoryAccess<V> hist(history);
  const std::size_t nm = materials.size();
  const law::Coefficients c0 = law::CoefficientsOf(pair[0]);
  const BatchParams prm{dt_history, settings.dt_s, settings.max_overlap_fraction};
  BatchSums sums;

  for (std::uint32_t i = begin; i < end; ++i) fo[i] = {}, to[i] = {};
  std::fill(s.ghost_force.begin(), s.ghost_force.end(), Vec3{});
  std::fill(s.ghost_torque.begin(), s.ghost_torque.end(), Vec3{});

  std::uint32_t n = 0;
  auto flush = [&] {
    for (std::uint32_t m = 0; m < n; ++m) {  // gather the partners' state
      const std::uint32_t i = b.i[m], j = b.j[m];
      const double ri = rp[i], rj = rp[j];
      b.ri[m] = ri, b.rj[m] = rj;
      b.im[m] = imp[i] + imp[j];
      const Vec3 vr = vp[i] - vp[j];
      const Vec3 ws = ri * wp[i] + rj * wp[j];
      b.vx[m] = vr.x, b.vy[m] = vr.y, b.vz[m] = vr.z;
      b.wx[m] = ws.x, b.wy[m] = ws.y, b.wz[m] = ws.z;
      if constexpr (V::Rolling::kOn) {
        const Vec3 wr = wp[i] - wp[j];
        b.qx[m] = wr.x, b.qy[m] = wr.y, b.qz[m] = wr.z;
      }
      hist.gather(b, m, b.k[m]);
      if constexpr (V::kMixed) GatherCoefficients<V>(b, m, pair[material[i] * nm + material[j]]);
      if constexpr (V::Tally::kOn) {
        b.in_i[m] = in_stress_region[i];
        b.in_j[m] = in_stress_region[j];
      }
    }
    RunBatch<V, false>(b, n, c0, prm);
    for (std::uint32_t m = 0; m < n; ++m) {  // scatter in list order
      const std::uint32_t i = b.i[m], j = b.j[m];
      hist.scatter(b, m, b.k[m]);
      const Vec3 force{b.fx[m], b.fy[m], b.fz[m]};
      const Vec3 lever{b.lx[m], b.ly[m], b.lz[m]};
      Vec3 ti = -b.ri[m] * lever, tj = -b.rj[m] * lever;
      if constexpr (V::Rolling::kOn) {
        const Vec3 mr{b.rx[m], b.ry[m], b.rz[m]};
        ti -= mr, tj += mr;
      }
      fo[i] += force;
      to[i] += ti;
      if (j < end) {
        fo[j] -= force;
        to[j] += tj;
      } else {
        gf[j - end] -= force;
        gt[j - end] += tj;
      }
    }
    n = 0;
  };

  // The filter keeps its count and the row's end in locals: written through `n` (which flush
  // reads) and reread from `rs` (which the batch's stores could alias), they would go through
  // memory on every listed pair.
  for (std::uint32_t i = begin; i < end; ++i) {
    const Vec3 xi = xp[i];
    const double ri = rp[i];
    const std::uint32_t row_end = rs[i + 1];
    std::uint32_t count = n;
    for (std::uint32_t k = rs[i]; k < row_end; ++k) {
      const std::uint32_t j = nb[k];
      const Vec3 d = xi - xp[j];
      const double rsum = ri + rp[j];
      const bool touch = Norm2(d) < rsum * rsum;
      b.k[count] = k, b.i[count] = i, b.j[count] = j;
      b.dx[count] = d.x, b.dy[count] = d.y, b.dz[count] = d.z;
      count += static_cast<std::uint32_t>(touch) | hist.holds(k);
      if (count == kLanes) n = count, flush(), count = 0;
    }
    n = count;
  }
  flush();
  Collect(b, V::Tally::kOn, sums);
  s.overlap_excess = std::max(s.overlap_excess, sums.excess);
  if constexpr (V::Tally::kOn) Book(sums, false, s.tally);
}

// ------------------------------------------------------------------------------------------------
// Grain-wall contacts: the same law, the wall as a partner of infinite radius and mass moving
// with its body.

template <class V, class Geometry>
void Engine::Impl::wall_forces(WallData& wall, const Geometry& g, double dt_history,
                               ThreadScratch& s, std::size_t wall_index, int t) {
  const std::uint32_t k_begin = wall.thread_begin[static_cast<std::size_t>(t)];
  const std::uint32_t k_end = wall.thread_begin[static_cast<std::size_t>(t) + 1];
  if (k_begin == k_end) return;
  ContactBatch& b = s.batch.front();
  const std::uint32_t* __restrict gi = wall.grain.data();
  const HistoryAccess<V> hist(wall.history);
  const double dz = body_dz(wall.body);
  const Vec3 vw = body_velocity(wall.body);
  const double dt = settings.dt_s;
  const law::Coefficients c0 = law::CoefficientsOf(wall.constants[0]);
  const BatchParams prm{dt_history, dt, settings.max_overlap_fraction};
  BatchSums sums;
  Vec3 total{};

  std::uint32_t n = 0;
  auto flush = [&] {
    for (std::uint32_t m = 0; m < n; ++m) {
      const std::uint32_t i = b.i[m];
      const double ri = radius[i];
      b.ri[m] = ri;
      b.im[m] = inv_mass[i];
      const Vec3 vr = v[i] - vw;
      const Vec3 ws = ri * w[i];
      b.vx[m] = vr.x, b.vy[m] = vr.y, b.vz[m] = vr.z;
      b.wx[m] = ws.x, b.wy[m] = ws.y, b.wz[m] = ws.z;
      if constexpr (V::Rolling::kOn) b.qx[m] = w[i].x, b.qy[m] = w[i].y, b.qz[m] = w[i].z;
      hist.gather(b, m, b.k[m]);
      if constexpr (V::kMixed) GatherCoefficients<V>(b, m, wall.constants[material[i]]);
      if constexpr (V::Tally::kOn) b.in_i[m] = in_stress_region[i];
      if constexpr (V::Tally::kExact) {  // the contact one step back
        const WallDistance before = Distance(g, x[i] - dt * v[i], dz - dt * vw.z);
        b.ox[m] = before.normal.x, b.oy[m] = before.normal.y, b.oz[m] = before.normal.z;
        b.odelta[m] = ri - before.distance;
      }
    }
    RunBatch<V, true>(b, n, c0, prm);
    for (std::uint32_t m = 0; m < n; ++m) {
      const std::uint32_t i = b.i[m];
      hist.scatter(b, m, b.k[m]);
      const Vec3 force{b.fx[m], b.fy[m], b.fz[m]};
      Vec3 ti = -b.ri[m] * Vec3{b.lx[m], b.ly[m], b.lz[m]};
      if constexpr (V::Rolling::kOn) ti -= Vec3{b.rx[m], b.ry[m], b.rz[m]};
      f[i] += force;
      torque[i] += ti;
      total -= force;
    }
    n = 0;
  };

  for (std::uint32_t k = k_begin; k < k_end; ++k) {
    const std::uint32_t i = gi[k];
    const WallDistance wd = Distance(g, x[i], dz);
    const double delta = radius[i] - wd.distance;
    b.k[n] = k, b.i[n] = i;
    b.dx[n] = wd.normal.x, b.dy[n] = wd.normal.y, b.dz[n] = wd.normal.z;
    b.delta[n] = delta;
    n += static_cast<std::uint32_t>(delta > 0) | hist.holds(k);
    if (n == kLanes) flush();
  }
  flush();
  Collect(b, V::Tally::kOn, sums);
  s.overlap_excess = std::max(s.overlap_excess, sums.excess);
  s.wall_force[wall_index] += total;
  if constexpr (V::Tally::kOn) {
    Book(sums, true, s.tally);
    if constexpr (V::Tally::kMovingWallWork) s.tally.work_moving_walls_J -= Dot(total, vw) * dt;
  }
}

// ------------------------------------------------------------------------------------------------
// One force evaluation

template <class V>
void Engine::Impl::compute_forces(double dt_history, bool kick) {
  for (auto& s : scratch) {
    s.tally = {};
    s.wall_force.assign(walls.size(), Vec3{});
    s.overlap_excess = -std::numeric_limits<double>::infinity();
    s.first_bad = kNoIndex;
    if (s.batch.empty()) {
      s.batch.resize(1);
      BatchSums discard;
      Collect(s.batch.front(), true, discard);  // clears the accumulators
    }
  }
  ThreadTeam& members = team();
  members.run([&](int t) {
    ThreadScratch& s = scratch[static_cast<std::size_t>(t)];
    pair_forces<V>(t, dt_history);
    for (std::size_t wi = 0; wi < walls.size(); ++wi) {
      WallData& wall = walls[wi];
      if (!wall.enabled || wall.grain.empty()) continue;
      std::visit([&](const auto& g) { wall_forces<V>(wall, g, dt_history, s, wi, t); },
                 wall.geometry);
    }
    members.barrier();
    const std::uint32_t begin = chunk[static_cast<std::size_t>(t)];
    const std::uint32_t end = chunk[static_cast<std::size_t>(t) + 1];
    for (int u = 0; u < t; ++u) {
      const ThreadScratch& g = scratch[static_cast<std::size_t>(u)];
      const std::uint32_t base = chunk[static_cast<std::size_t>(u) + 1];
      const std::uint32_t lo = std::max(begin, base);
      const std::uint32_t hi =
          std::min<std::uint32_t>(end, base + static_cast<std::uint32_t>(g.ghost_force.size()));
      for (std::uint32_t j = lo; j < hi; ++j) {
        f[j] += g.ghost_force[j - base];
        torque[j] += g.ghost_torque[j - base];
      }
    }
    if (kick) second_kick(t);
  });
  // Combine per-thread results in thread order (reproducible for a given thread count).
  for (auto& wall : walls) wall.force = {};
  for (auto& body : bodies) body.state.contact_force_N = 0;
  for (const auto& s : scratch)
    for (std::size_t wi = 0; wi < walls.size(); ++wi) walls[wi].force += s.wall_force[wi];
  for (const auto& wall : walls)
    if (wall.body >= 0)
      bodies[static_cast<std::size_t>(wall.body)].state.contact_force_N += wall.force.z;
  if constexpr (V::Tally::kOn) {
    // Exact tally: a set-up pass (no step taken) and the first pass after the memories were reset
    // only record the forces.
    merge_thread_sums(dt_history > 0 && (!V::Tally::kExact || memory_primed));
    if constexpr (V::Tally::kExact) memory_primed = true, primed_mode = TallyMode::kExact;
  }
  counts_valid = false;
}

// The threads' sums, in thread order, into the tallies: dissipation and work accumulate (unless
// the pass took no step), the state of the last step is replaced.
void Engine::Impl::merge_thread_sums(bool accumulate) {
  Tallies step;
  for (const auto& s : scratch)
    VisitTallies([](const char*, TallyKind, auto& sum, const auto& part) { Add(sum, part); }, step,
                 s.tally);
  VisitTallies(
      [&](const char*, TallyKind kind, auto& total, const auto& part) {
        if (kind == TallyKind::kState)
          total = part;
        else if (accumulate)
          Add(total, part);
      },
      tallies, step);
}

// kBalance: grains about to be removed carry their velocity-Verlet kinetic energy and their
// contacts' elastic energy out of the system, not into the dissipation. (The stiffnesses come
// from the law itself; the springs are the stored ones, as in the last step's elastic energy.)
void Engine::Impl::unbook_removed(const std::vector<std::uint8_t>& keep) {
  if (!forces_valid) return;  // the next step starts the balance afresh anyway
  double kinetic = 0, elastic_n = 0, elastic_t = 0;
  for (std::size_t i = 0; i < x.size(); ++i)
    if (!keep[i]) kinetic += verlet_kinetic(i);
  auto book = [&](const ContactConstants& cc, const Vec3& n, double delta, double reff,
                  const Vec3& spring) {
    law::Contact k{n, delta, reff, 1.0, {}, {}, {}};
    const law::Parts p =
        law::Evaluate<law::NoRolling, double>(law::CoefficientsOf(cc), k, spring, 0.0);
    elastic_n += 0.4 * p.fn_elastic * delta;
    elastic_t += 0.5 * p.kt * Norm2(spring);
  };
  const std::size_t nm = materials.size();
  for (std::size_t i = 0; i < listed_grains; ++i)
    for (std::uint32_t k = row_start[i]; k < row_start[i + 1]; ++k) {
      const std::uint32_t j = neighbour[k];
      if (keep[i] && keep[j]) continue;
      const Vec3 d = x[i] - x[j];
      const double r = Norm(d), delta = radius[i] + radius[j] - r;
      if (delta > 0)
        book(pair[material[i] * nm + material[j]], d * (1.0 / r), delta,
             radius[i] * radius[j] / (radius[i] + radius[j]), history.spring.get(k));
    }
  for (const WallData& wall : walls) {
    if (!wall.enabled) continue;
    const double dz = body_dz(wall.body);
    for (std::size_t k = 0; k < wall.grain.size(); ++k) {
      const std::uint32_t i = wall.grain[k];
      if (keep[i]) continue;
      const WallDistance wd =
          std::visit([&](const auto& g) { return Distance(g, x[i], dz); }, wall.geometry);
      const double delta = radius[i] - wd.distance;
      if (delta > 0)
        book(wall.constants[material[i]], wd.normal, delta, radius[i], wall.history.spring.get(k));
    }
  }
  tallies.verlet_kinetic_J -= kinetic;
  tallies.elastic_normal_J -= elastic_n;
  tallies.elastic_tangential_J -= elastic_t;
}

// ------------------------------------------------------------------------------------------------
// Law selection: one compiled variant per rolling model, tally, spring precision and material
// count.

namespace {
template <class Rolling, class Tally, class Real>
Engine::Impl::ForceFn Pick(bool mixed) {
  if (mixed) return &Engine::Impl::compute_forces<Variant<Rolling, Tally, Real, true>>;
  return &Engine::Impl::compute_forces<Variant<Rolling, Tally, Real, false>>;
}
template <class Rolling, class Tally>
Engine::Impl::ForceFn PickPrecision(bool single, bool mixed) {
  return single ? Pick<Rolling, Tally, float>(mixed) : Pick<Rolling, Tally, double>(mixed);
}
template <class Rolling>
Engine::Impl::ForceFn PickTally(bool on, TallyMode mode, bool single, bool mixed) {
  if (!on) return PickPrecision<Rolling, law::NoTally>(single, mixed);
  if (mode == TallyMode::kExact) return PickPrecision<Rolling, law::ExactTally>(single, mixed);
  if (mode == TallyMode::kBalance) return PickPrecision<Rolling, law::BalanceTally>(single, mixed);
  return PickPrecision<Rolling, law::PowerTally>(single, mixed);
}
}  // namespace

void Engine::Impl::select_law() {
  const bool single = settings.springs == SpringPrecision::kFloat;
  force_fn = rolling() ? PickTally<law::CdtRolling>(tallies_on, tally_mode, single, mixed())
                       : PickTally<law::NoRolling>(tallies_on, tally_mode, single, mixed());
  force_fn_untallied = rolling() ? PickTally<law::CdtRolling>(false, tally_mode, single, mixed())
                                 : PickTally<law::NoRolling>(false, tally_mode, single, mixed());
}

void Engine::Impl::refresh_constants() {
  const std::size_t nm = materials.size();
  pair.assign(nm * nm, {});
  pair_override.resize(nm * nm, {0, 0, 0, 0});
  for (std::size_t a = 0; a < nm; ++a)
    for (std::size_t b = 0; b < nm; ++b) {
      const auto& o = pair_override[a * nm + b];
      pair[a * nm + b] = o[3] != 0 ? MixMaterials(materials[a], materials[b], o[0], o[1], o[2])
                                   : MixMaterials(materials[a], materials[b]);
    }
  const SpringPrecision precision = settings.springs;
  history.spring.set_precision(precision);
  for (auto& wall : walls) {
    wall.constants.resize(nm);
    for (std::size_t a = 0; a < nm; ++a)
      wall.constants[a] = pair[static_cast<std::size_t>(wall.material) * nm + a];
    wall.history.spring.set_precision(precision);
  }
  select_law();
  constants_dirty = false;
}

// Exact tally: memories sized to the lists (zero, i.e. unprimed, when they were not kept); none
// otherwise.
void Engine::Impl::ensure_memory() {
  auto fit = [&](History& h, std::size_t n) {
    if (!exact()) {
      h.release_memory();
      if (primed_mode == TallyMode::kExact) memory_primed = false;
      return;
    }
    if (h.memory.size() != n) {
      h.memory.assign(n, {});
      memory_primed = false;
    }
    if (rolling() && h.rolling_memory.size() != n) {
      h.rolling_memory.assign(n, {});
      memory_primed = false;
    }
  };
  fit(history, neighbour.size());
  for (auto& wall : walls) fit(wall.history, wall.grain.size());
}

}  // namespace silotwin::dem
