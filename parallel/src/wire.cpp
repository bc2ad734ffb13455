#include "silotwin/parallel/wire.hpp"

#include <bit>
#include <cstring>

#include "silotwin/core/error.hpp"

namespace silotwin::parallel {

static_assert(std::endian::native == std::endian::little,
              "the wire layout is the little-endian memory image");

WireWriter& WireWriter::u64(std::uint64_t v) {
  char b[8];
  std::memcpy(b, &v, 8);
  out_.append(b, 8);
  return *this;
}

WireWriter& WireWriter::f64(double v) { return u64(std::bit_cast<std::uint64_t>(v)); }

WireWriter& WireWriter::str(std::string_view s) {
  u64(s.size());
  out_.append(s);
  return *this;
}

WireWriter& WireWriter::doubles(std::span<const double> v) {
  u64(v.size());
  const std::size_t at = out_.size();
  out_.resize(at + 8 * v.size());
  if (!v.empty()) std::memcpy(out_.data() + at, v.data(), 8 * v.size());
  return *this;
}

std::string_view WireReader::take(std::size_t n) {
  if (n > in_.size()) throw RunError("truncated message between workers");
  const std::string_view head = in_.substr(0, n);
  in_.remove_prefix(n);
  return head;
}

std::uint64_t WireReader::u64() {
  std::uint64_t v = 0;
  std::memcpy(&v, take(8).data(), 8);
  return v;
}

double WireReader::f64() { return std::bit_cast<double>(u64()); }

std::string WireReader::str() { return std::string(take(u64())); }

std::vector<double> WireReader::doubles() {
  const std::uint64_t n = u64();
  if (n > in_.size() / 8) throw RunError("truncated message between workers");
  std::vector<double> v(n);
  if (n) std::memcpy(v.data(), take(8 * n).data(), 8 * n);
  return v;
}

void WireReader::expect_end() const {
  if (!in_.empty()) throw RunError("message between workers longer than expected");
}

void WriteRun(WireWriter& w, const Run& run) {
  w.str(run.name).str(run.kind).u64(run.columns.size());
  for (const Column& c : run.columns)
    w.str(c.name).str(c.unit).str(c.description).doubles(c.values);
  w.u64(run.files.size());
  for (const auto& [k, v] : run.files) w.str(k).str(v);
  w.u64(run.info.size());
  for (const auto& [k, v] : run.info) w.str(k).str(v);
  w.u64(run.numbers.size());
  for (const auto& [k, v] : run.numbers) w.str(k).f64(v);
}

Run ReadRun(WireReader& r) {
  Run run;
  run.name = r.str();
  run.kind = r.str();
  for (std::uint64_t n = r.u64(); n > 0; --n) {
    Column c;
    c.name = r.str();
    c.unit = r.str();
    c.description = r.str();
    c.values = r.doubles();
    run.columns.push_back(std::move(c));
  }
  for (std::uint64_t n = r.u64(); n > 0; --n) {
    std::string k = r.str();
    run.files[k] = r.str();
  }
  for (std::uint64_t n = r.u64(); n > 0; --n) {
    std::string k = r.str();
    run.info[k] = r.str();
  }
  for (std::uint64_t n = r.u64(); n > 0; --n) {
    std::string k = r.str();
    run.numbers[k] = r.f64();
  }
  return run;
}

}  // namespace silotwin::parallel
