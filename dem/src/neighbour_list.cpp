// Neighbour lists: cell grid, spatial sort, half Verlet list, wall lists, history transfer,
// thread chunks.
#include <algorithm>
#include <cmath>
#include <limits>
#include <variant>

#ifdef __GLIBC__
#include <malloc.h>
#endif

#include "engine_impl.hpp"

namespace silotwin::dem {

namespace {

// Gathers v[order[k]] into a new vector (order: new index -> old index).
template <class T>
void Permute(std::vector<T>& v, const std::vector<std::uint32_t>& order) {
  std::vector<T> out(order.size());
  for (std::size_t k = 0; k < order.size(); ++k) out[k] = v[order[k]];
  v.swap(out);
}

// The slot of an entry carried from the old list; its top bit says the pair's order flipped.
constexpr std::uint32_t kFlipped = 0x80000000u;

// A cell grid over the kept grains' bounding box: cells at least one cut-off wide, no more than
// ~2 per grain (far-flung grains make cells larger, never wrong); z slowest, so each thread's
// chunk of the sorted grains is a horizontal slab.
struct CellGrid {
  Vec3 lo;
  double sx = 0, sy = 0, sz = 0;  // cells per metre
  std::size_t nx = 1, ny = 1, nz = 1;

  CellGrid(const Vec3& lo_, const Vec3& hi, std::size_t n, double cut) : lo(lo_) {
    double cell = cut;
    if (n > 0) {
      for (;;) {
        auto count = [&](double extent) {
          return std::max<std::size_t>(1, static_cast<std::size_t>(std::floor(extent / cell)));
        };
        nx = count(hi.x - lo.x), ny = count(hi.y - lo.y), nz = count(hi.z - lo.z);
        if (static_cast<double>(nx) * static_cast<double>(ny) * static_cast<double>(nz) <=
            2.0 * static_cast<double>(n) + 64)
          break;
        cell *= 1.25;
      }
    }
    sx = static_cast<double>(nx) / std::max(hi.x - lo.x, 1e-300);
    sy = static_cast<double>(ny) / std::max(hi.y - lo.y, 1e-300);
    sz = static_cast<double>(nz) / std::max(hi.z - lo.z, 1e-300);
  }
  std::size_t cells() const { return nx * ny * nz; }
  std::size_t of(const Vec3& p) const {
    auto clamp = [](double u, std::size_t m) {
      const auto c = static_cast<std::ptrdiff_t>(u);
      return static_cast<std::size_t>(
          std::clamp<std::ptrdiff_t>(c, 0, static_cast<std::ptrdiff_t>(m) - 1));
    };
    return (clamp((p.z - lo.z) * sz, nz) * ny + clamp((p.y - lo.y) * sy, ny)) * nx +
           clamp((p.x - lo.x) * sx, nx);
  }
};

}  // namespace

// ------------------------------------------------------------------------------------------------
// Histories

void SpringStore::set_precision(SpringPrecision p) {
  const bool single = p == SpringPrecision::kFloat;
  if (single == single_) return;
  const std::vector<Vec3> kept = values();
  single_ = single;
  assign(kept);
}

std::vector<Vec3> SpringStore::values() const {
  std::vector<Vec3> out(size());
  for (std::size_t k = 0; k < out.size(); ++k) out[k] = get(k);
  return out;
}

void SpringStore::assign(const std::vector<Vec3>& values) {
  release();
  reserve(values.size());
  for (const Vec3& s : values) push_back(s);
}

void History::reserve_like(const History& old, std::size_t n, bool memories, bool rolling) {
  spring.set_precision(old.spring.single() ? SpringPrecision::kFloat : SpringPrecision::kDouble);
  spring.reserve(n);
  if (memories) memory.reserve(n);
  if (rolling) rolling_memory.reserve(n);
}

void History::append(const History& old, std::uint32_t from, bool memories, bool rolling) {
  const std::uint32_t slot = from & ~kFlipped;
  const bool none = from == kNoIndex;
  // Vectors flip with the pair's order; the normal force part (along the normal) does not.
  const float sign = !none && (from & kFlipped) ? -1.0f : 1.0f;
  spring.push_back(none ? Vec3{} : old.spring.get(slot) * static_cast<double>(sign));
  if (memories) {
    ContactMemory m = none ? ContactMemory{} : old.memory[slot];
    for (float& c : m.ft_damping) c *= sign;
    memory.push_back(m);
  }
  if (rolling) {
    RollingMemory r = none ? RollingMemory{} : old.rolling_memory[slot];
    for (auto& c : r) c *= sign;
    rolling_memory.push_back(r);
  }
}

// ------------------------------------------------------------------------------------------------
// Rebuild

void Engine::Impl::rebuild(const std::vector<std::uint8_t>* keep) {
  const std::vector<std::uint32_t> order = sort_grains(keep);
  build_pair_list(order);
  build_wall_lists(order);
  for (auto& b : bodies) b.z_at_rebuild = b.state.z_m;
  wall_moved = 0;
  partition_threads();
  counts_valid = false;
  ++rebuilds;
  list_dirty = false;
#if defined(__GLIBC__) && !defined(__SANITIZE_ADDRESS__)
  // The old list's pages go back to the system now: glibc keeps freed heap memory (its mmap
  // threshold grows to the size of freed arrays), so without this the process would hold the
  // old and the new list of every rebuild (RSS growing towards twice the engine's arrays).
  // Not under AddressSanitizer: its allocator replaces glibc's, whose heap is then never set up,
  // and the first malloc_trim sets it up unlocked, so two sweep workers trimming at once crash
  // (a SEGV in mtrim, or glibc's arena assertion when a worker ends).
  malloc_trim(0);
#endif
}

// Sorts the kept grains by cell (a counting sort) and permutes the grain arrays; returns the
// order (new index -> old index). The pair list still describes the old indices.
std::vector<std::uint32_t> Engine::Impl::sort_grains(const std::vector<std::uint8_t>* keep) {
  const std::size_t n_old = x.size();
  constexpr double kInf = std::numeric_limits<double>::infinity();
  Vec3 lo{kInf, kInf, kInf}, hi{-kInf, -kInf, -kInf};
  std::size_t n = 0;
  max_radius = 0;
  for (std::size_t i = 0; i < n_old; ++i) {
    if (keep && !(*keep)[i]) continue;
    ++n;
    lo = {std::min(lo.x, x[i].x), std::min(lo.y, x[i].y), std::min(lo.z, x[i].z)};
    hi = {std::max(hi.x, x[i].x), std::max(hi.y, x[i].y), std::max(hi.z, x[i].z)};
    max_radius = std::max(max_radius, radius[i]);
  }
  const CellGrid grid(lo, hi, n, 2 * max_radius + settings.skin_m);
  std::vector<std::uint32_t> cell_start(grid.cells() + 1, 0);
  std::vector<std::uint32_t> cell_index(n_old, kNoIndex);
  for (std::size_t i = 0; i < n_old; ++i) {
    if (keep && !(*keep)[i]) continue;
    cell_index[i] = static_cast<std::uint32_t>(grid.of(x[i]));
    ++cell_start[cell_index[i] + 1];
  }
  for (std::size_t c = 0; c < grid.cells(); ++c) cell_start[c + 1] += cell_start[c];
  std::vector<std::uint32_t> order(n);
  for (std::size_t i = 0; i < n_old; ++i)
    if (cell_index[i] != kNoIndex)
      order[cell_start[cell_index[i]]++] = static_cast<std::uint32_t>(i);
  for (auto* a : {&x, &v, &w, &f, &torque}) Permute(*a, order);
  Permute(radius, order);
  Permute(inv_mass, order);
  Permute(inv_inertia, order);
  Permute(id, order);
  Permute(material, order);
  if (in_stress_region.size() == n_old)
    Permute(in_stress_region, order);
  else
    in_stress_region.clear();
  x_ref = x;
  return order;
}

// The new half list over the sorted grains (partners j > i within cut-off + skin, found in the
// own and the 13 forward cells), each pair's history carried from the old list.
void Engine::Impl::build_pair_list(const std::vector<std::uint32_t>& order) {
  const std::size_t n = order.size();
  const double skin = settings.skin_m;
  constexpr double kInf = std::numeric_limits<double>::infinity();
  Vec3 lo{kInf, kInf, kInf}, hi{-kInf, -kInf, -kInf};
  for (const Vec3& p : x)
    lo = {std::min(lo.x, p.x), std::min(lo.y, p.y), std::min(lo.z, p.z)},
    hi = {std::max(hi.x, p.x), std::max(hi.y, p.y), std::max(hi.z, p.z)};
  const CellGrid grid(lo, hi, n, 2 * max_radius + skin);
  std::vector<std::uint32_t> cell_start(grid.cells() + 1, 0);
  for (const Vec3& p : x) ++cell_start[grid.of(p) + 1];
  for (std::size_t c = 0; c < grid.cells(); ++c) cell_start[c + 1] += cell_start[c];

  // The slot of the pair (a, b) of old indices in the old list, flagged when a > b.
  const std::size_t old_listed = listed_grains;
  auto old_slot = [&](std::uint32_t a, std::uint32_t b) {
    std::uint32_t flipped = 0;
    if (a > b) std::swap(a, b), flipped = kFlipped;
    if (a < old_listed && b < old_listed)
      for (std::uint32_t k = row_start[a]; k < row_start[a + 1]; ++k)
        if (neighbour[k] == b) return k | flipped;
    return kNoIndex;
  };
  // Two passes over the candidate pairs: count each row, then fill arrays of exactly that size,
  // each pair's history carried as it is found (the old list and its histories are the only
  // other copy held meanwhile: the rebuild's peak memory).
  const auto inx = static_cast<std::ptrdiff_t>(grid.nx), iny = static_cast<std::ptrdiff_t>(grid.ny),
             inz = static_cast<std::ptrdiff_t>(grid.nz);
  auto for_each_partner = [&](std::size_t i, auto&& visit) {
    // The grains are sorted by cell, so row i's cell is that of x[i].
    const std::size_t c = grid.of(x[i]);
    const auto cx = static_cast<std::ptrdiff_t>(c % grid.nx);
    const auto cy = static_cast<std::ptrdiff_t>((c / grid.nx) % grid.ny);
    const auto cz = static_cast<std::ptrdiff_t>(c / (grid.nx * grid.ny));
    const Vec3 xi = x[i];
    const double ri = radius[i];
    auto consider = [&](std::uint32_t j) {
      const double cut = ri + radius[j] + skin;
      if (Norm2(xi - x[j]) < cut * cut) visit(j);
    };
    for (auto j = static_cast<std::uint32_t>(i + 1); j < cell_start[c + 1]; ++j) consider(j);
    for (std::ptrdiff_t dz = 0; dz <= 1; ++dz)
      for (std::ptrdiff_t dy = -1; dy <= 1; ++dy)
        for (std::ptrdiff_t dx = -1; dx <= 1; ++dx) {
          if (dz == 0 && (dy < 0 || (dy == 0 && dx <= 0))) continue;  // the 13 forward cells
          const std::ptrdiff_t ox = cx + dx, oy = cy + dy, oz = cz + dz;
          if (ox < 0 || oy < 0 || oz < 0 || ox >= inx || oy >= iny || oz >= inz) continue;
          const auto d = static_cast<std::size_t>((oz * iny + oy) * inx + ox);
          for (std::uint32_t j = cell_start[d]; j < cell_start[d + 1]; ++j) consider(j);
        }
  };
  std::vector<std::uint32_t> new_start(n + 1, 0);
  for (std::size_t i = 0; i < n; ++i) {
    std::uint32_t count = 0;
    for_each_partner(i, [&](std::uint32_t) { ++count; });
    new_start[i + 1] = new_start[i] + count;
  }
  const bool memories = exact() && history.memory.size() == neighbour.size();
  const bool rolling_memories = memories && rolling();
  std::vector<std::uint32_t> new_neighbour(new_start[n]);
  History carried;
  carried.reserve_like(history, new_neighbour.size(), memories, rolling_memories);
  for (std::size_t i = 0; i < n; ++i) {
    std::uint32_t k = new_start[i];
    for_each_partner(i, [&](std::uint32_t j) {
      new_neighbour[k++] = j;
      carried.append(history, old_slot(order[i], order[j]), memories, rolling_memories);
    });
  }
  std::vector<std::uint32_t>().swap(cell_start);
  history = std::move(carried);
  row_start.swap(new_start);
  neighbour.swap(new_neighbour);
  listed_grains = n;
}

// Each wall's list: the grains within skin of it, their histories carried over.
void Engine::Impl::build_wall_lists(const std::vector<std::uint32_t>& order) {
  const std::size_t n = order.size();
  std::size_t n_old = 0;  // grains before the sort
  for (std::uint32_t o : order) n_old = std::max<std::size_t>(n_old, o + 1);
  for (const WallData& wall : walls)
    for (std::uint32_t g : wall.grain) n_old = std::max<std::size_t>(n_old, g + 1);
  std::vector<std::uint32_t> old_slot(n_old, kNoIndex);
  for (WallData& wall : walls) {
    for (std::size_t k = 0; k < wall.grain.size(); ++k)
      old_slot[wall.grain[k]] = static_cast<std::uint32_t>(k);
    std::vector<std::uint32_t> grains;
    const bool memories = exact() && wall.history.memory.size() == wall.grain.size();
    History carried;
    carried.reserve_like(wall.history, 0, memories, memories && rolling());
    if (wall.enabled) {
      const double dz = body_dz(wall.body);
      std::visit(
          [&](const auto& g) {
            for (std::uint32_t i = 0; i < n; ++i)
              if (Distance(g, x[i], dz).distance < radius[i] + settings.skin_m) {
                grains.push_back(i);
                carried.append(wall.history, old_slot[order[i]], memories, memories && rolling());
              }
          },
          wall.geometry);
    }
    for (std::uint32_t g : wall.grain) old_slot[g] = kNoIndex;
    wall.history = std::move(carried);
    wall.grain.swap(grains);
  }
}

// Thread chunks balanced by work (listed pairs plus a share for the grain itself); a function of
// the list only, so a restored list gives the same chunks. Each thread writes forces on grains of
// its own chunk directly and on later grains into its ghost buffer, summed in thread order
// afterwards.
void Engine::Impl::partition_threads() {
  const std::size_t n = listed_grains;
  const int nt = threads();
  scratch.resize(static_cast<std::size_t>(nt));
  chunk.assign(static_cast<std::size_t>(nt) + 1, static_cast<std::uint32_t>(n));
  chunk[0] = 0;
  const double total = static_cast<double>(neighbour.size()) + 2.0 * static_cast<double>(n);
  std::uint32_t i = 0;
  for (int t = 1; t < nt; ++t) {
    const double target = total * t / nt;
    while (i < n && static_cast<double>(row_start[i]) + 2.0 * i < target) ++i;
    chunk[static_cast<std::size_t>(t)] = i;
  }
  for (int t = 0; t < nt; ++t) {
    const std::uint32_t end = chunk[static_cast<std::size_t>(t) + 1];
    std::uint32_t max_j = 0;
    bool any = false;
    for (std::uint32_t a = chunk[static_cast<std::size_t>(t)]; a < end; ++a)
      for (std::uint32_t k = row_start[a]; k < row_start[a + 1]; ++k)
        if (neighbour[k] >= end) max_j = std::max(max_j, neighbour[k]), any = true;
    const std::size_t ghosts = any ? max_j + 1 - end : 0;
    auto& s = scratch[static_cast<std::size_t>(t)];
    s.ghost_force.assign(ghosts, {});
    s.ghost_torque.assign(ghosts, {});
    s.wall_force.assign(walls.size(), {});
  }
  for (auto& wall : walls) {
    wall.thread_begin.assign(static_cast<std::size_t>(nt) + 1, 0);
    for (int t = 0; t <= nt; ++t)
      wall.thread_begin[static_cast<std::size_t>(t)] =
          static_cast<std::uint32_t>(std::lower_bound(wall.grain.begin(), wall.grain.end(),
                                                      chunk[static_cast<std::size_t>(t)]) -
                                     wall.grain.begin());
    wall.thread_begin[static_cast<std::size_t>(nt)] = static_cast<std::uint32_t>(wall.grain.size());
  }
}

void Engine::Impl::compute_contact_counts() const {
  contact_counts.assign(x.size(), 0);
  // (grains inserted since the last rebuild are not listed yet: they count no pair contact)
  const std::size_t rows = std::min(listed_grains, x.size());
  for (std::size_t i = 0; i < rows; ++i)
    for (std::uint32_t k = row_start[i]; k < row_start[i + 1]; ++k) {
      const std::uint32_t j = neighbour[k];
      if (j >= rows) continue;
      const double rs = radius[i] + radius[j];
      if (Norm2(x[i] - x[j]) < rs * rs) ++contact_counts[i], ++contact_counts[j];
    }
  for (const auto& wall : walls) {
    if (!wall.enabled) continue;
    const double dz = body_dz(wall.body);
    std::visit(
        [&](const auto& g) {
          for (std::uint32_t i : wall.grain)
            if (i < rows && Distance(g, x[i], dz).distance < radius[i]) ++contact_counts[i];
        },
        wall.geometry);
  }
  counts_valid = true;
}

}  // namespace silotwin::dem
