#include "silotwin/vision/render.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>
#include <sstream>

#include <fmt/format.h>
#include <unistd.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "silotwin/core/atomic_file.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/vision/camera.hpp"

namespace silotwin::vision {

// ---------------------------------------------------------------------------------------------
// Trajectory

Trajectory Trajectory::FromSamples(std::vector<double> t, std::vector<double> h) {
  if (t.size() != h.size() || t.size() < 2)
    throw InputError(
        fmt::format("trajectory: needs at least 2 samples of t_s and h_mm (got {})", t.size()));
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (!std::isfinite(t[i]) || !std::isfinite(h[i]))
      throw InputError(fmt::format("trajectory: sample {} is not finite", i));
    if (i > 0 && !(t[i] > t[i - 1]))
      throw InputError(fmt::format("trajectory: t_s must increase strictly (sample {})", i));
  }
  Trajectory tr;
  const std::size_t n = t.size();
  // PCHIP slopes (Fritsch-Carlson): harmonic mean of neighbouring secants, 0 at extrema.
  std::vector<double> secant(n - 1), slope(n, 0.0);
  for (std::size_t i = 0; i + 1 < n; ++i) secant[i] = (h[i + 1] - h[i]) / (t[i + 1] - t[i]);
  slope[0] = secant[0];
  slope[n - 1] = secant[n - 2];
  for (std::size_t i = 1; i + 1 < n; ++i) {
    if (secant[i - 1] * secant[i] <= 0) continue;
    const double w1 = 2 * (t[i + 1] - t[i]) + (t[i] - t[i - 1]);
    const double w2 = (t[i + 1] - t[i]) + 2 * (t[i] - t[i - 1]);
    slope[i] = (w1 + w2) / (w1 / secant[i - 1] + w2 / secant[i]);
  }
  tr.t_ = std::move(t);
  tr.h_ = std::move(h);
  tr.slope_ = std::move(slope);
  return tr;
}

namespace {

std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ',')) {
    cell.erase(0, cell.find_first_not_of(" \t\r\""));
    cell.erase(cell.find_last_not_of(" \t\r\"") + 1);
    out.push_back(cell);
  }
  return out;
}

}  // namespace

Trajectory Trajectory::Load(const std::filesystem::path& file, const std::string& run_name) {
  const std::string ext = file.extension().string();
  if (ext == ".csv" || ext == ".CSV") {
    std::ifstream in(file);
    if (!in) throw InputError(fmt::format("{}: cannot open the trajectory", file.string()));
    std::string line;
    if (!std::getline(in, line)) throw InputError(fmt::format("{}: empty file", file.string()));
    const auto header = SplitCsv(line);
    auto col = [&](const std::string& n) {
      return static_cast<long>(std::find(header.begin(), header.end(), n) - header.begin());
    };
    const long it = col("t_s");
    long ih = col("h_mm");
    if (ih == static_cast<long>(header.size())) ih = col("piston_z_mm");
    if (it == static_cast<long>(header.size()) || ih == static_cast<long>(header.size()))
      throw InputError(fmt::format("{}: the header needs the columns t_s and h_mm (or piston_z_mm)",
                                   file.string()));
    std::vector<double> t, h;
    int row = 1;
    while (std::getline(in, line)) {
      ++row;
      if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
      const auto cells = SplitCsv(line);
      try {
        t.push_back(std::stod(cells.at(static_cast<std::size_t>(it))));
        h.push_back(std::stod(cells.at(static_cast<std::size_t>(ih))));
      } catch (const std::exception&) {
        throw InputError(
            fmt::format("{}: line {}: not a number in t_s or h_mm", file.string(), row));
      }
    }
    try {
      return FromSamples(std::move(t), std::move(h));
    } catch (const InputError& e) {
      throw InputError(fmt::format("{}: {}", file.string(), e.what()));
    }
  }
  const auto runs = ReadRuns(file);
  for (const Run& r : runs) {
    if (!run_name.empty() && r.name != run_name) continue;
    const Column* t = r.find("t_s");
    const Column* h = r.find("h_mm");
    if (!h) h = r.find("piston_z_mm");
    if (t && h) {
      try {
        return FromSamples(t->values, h->values);
      } catch (const InputError& e) {
        throw InputError(fmt::format("{}: run '{}': {}", file.string(), r.name, e.what()));
      }
    }
    if (!run_name.empty())
      throw InputError(fmt::format("{}: run '{}' has no t_s and h_mm (or piston_z_mm) columns",
                                   file.string(), run_name));
  }
  throw InputError(fmt::format("{}: {}", file.string(),
                               run_name.empty() ? "no run with t_s and h_mm (or piston_z_mm)"
                                                : "no run named '" + run_name + "'"));
}

Trajectory Trajectory::ForcedDischarge(const Experiment& e, double t_open_s, double rise,
                                       double stop_mm) {
  const double h0 = e.silo.fill_height_mm.value_or(0.6 * e.silo.height_mm);
  const double q0 = e.beverloo_flow_per_s();
  if (!(q0 > 0)) throw InputError("forced discharge: the orifice is too small for Beverloo flow");
  const double gpm = e.grains_per_mm();
  auto speed = [&](double t, double h) {  // -dh/dt, mm/s
    if (t < t_open_s) return 0.0;
    const double on = 1.0 - std::exp(-(t - t_open_s) / 0.05 * 3.0);  // 50 ms plug opening
    const double stop = std::clamp((h - stop_mm) / 3.0, 0.0, 1.0);   // stops over the last 3 mm
    return on * std::sqrt(stop) * q0 * (1 + rise * (1 - h / h0)) / gpm;
  };
  std::vector<double> t{0.0}, h{h0};
  const double dt = 1e-3;
  while (h.back() > stop_mm + 1e-6 && t.back() < 120.0) {
    const double tn = t.back(), hn = h.back();
    const double k1 = speed(tn, hn), k2 = speed(tn + dt / 2, hn - dt / 2 * k1);
    const double k3 = speed(tn + dt / 2, hn - dt / 2 * k2), k4 = speed(tn + dt, hn - dt * k3);
    t.push_back(tn + dt);
    h.push_back(std::max(stop_mm, hn - dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)));
    if (k1 == 0 && tn > t_open_s) break;
  }
  return FromSamples(std::move(t), std::move(h));
}

double Trajectory::h_mm(double t) const {
  if (t <= t_.front()) return h_.front();
  if (t >= t_.back()) return h_.back();
  const auto i =
      static_cast<std::size_t>(std::upper_bound(t_.begin(), t_.end(), t) - t_.begin()) - 1;
  const double dt = t_[i + 1] - t_[i], s = (t - t_[i]) / dt;
  const double h00 = (1 + 2 * s) * (1 - s) * (1 - s), h10 = s * (1 - s) * (1 - s);
  const double h01 = s * s * (3 - 2 * s), h11 = s * s * (s - 1);
  return h00 * h_[i] + h10 * dt * slope_[i] + h01 * h_[i + 1] + h11 * dt * slope_[i + 1];
}

double Trajectory::dh_dt(double t) const {
  if (t <= t_.front() || t >= t_.back()) return 0.0;
  const auto i =
      static_cast<std::size_t>(std::upper_bound(t_.begin(), t_.end(), t) - t_.begin()) - 1;
  const double dt = t_[i + 1] - t_[i], s = (t - t_[i]) / dt;
  const double d00 = 6 * s * s - 6 * s, d10 = 3 * s * s - 4 * s + 1;
  const double d01 = -6 * s * s + 6 * s, d11 = 3 * s * s - 2 * s;
  return (d00 * h_[i] + d01 * h_[i + 1]) / dt + d10 * slope_[i] + d11 * slope_[i + 1];
}

Codec ParseCodec(const std::string& name) {
  if (name == "ffv1") return Codec::kFfv1;
  if (name == "h264") return Codec::kH264;
  if (name == "mjpeg") return Codec::kMjpeg;
  if (name == "png") return Codec::kPng8;
  if (name == "png16") return Codec::kPng16;
  if (name == "tiff16") return Codec::kTiff16;
  throw InputError(
      fmt::format("codec '{}': expected ffv1, h264, mjpeg, png, png16 or tiff16", name));
}

// ---------------------------------------------------------------------------------------------
// Renderer

namespace {

// CDF of the sum of two centred uniforms of widths a and b: the fraction of a pixel footprint
// (a square turned by the roll, projected on one axis) that lies below offset t. Exact
// area-integration of a straight edge.
double FootprintCdf(double t, double a, double b) {
  if (a < b) std::swap(a, b);
  const double s = t + 0.5 * (a + b);
  if (s <= 0) return 0;
  if (s >= a + b) return 1;
  if (b < 1e-9) return s / a;
  if (s < b) return s * s / (2 * a * b);
  if (s <= a) return (s - 0.5 * b) / a;
  const double r = a + b - s;
  return 1 - r * r / (2 * a * b);
}

// A texture in mm, pre-filtered with the pixel box so that bilinear samples approximate area
// integrals. Values are zero-mean, unit standard deviation.
struct Texture {
  cv::Mat field;  // CV_32F, rows = z, cols = x
  double mm_per_texel = 0.1, x0_mm = 0, z0_mm = 0;
  double sample(double x_mm, double z_mm) const {
    const double u = (x_mm - x0_mm) / mm_per_texel, v = (z_mm - z0_mm) / mm_per_texel;
    const int iu = std::clamp(static_cast<int>(std::floor(u)), 0, field.cols - 2);
    const int iv = std::clamp(static_cast<int>(std::floor(v)), 0, field.rows - 2);
    const double fu = std::clamp(u - iu, 0.0, 1.0), fv = std::clamp(v - iv, 0.0, 1.0);
    const float* r0 = field.ptr<float>(iv);
    const float* r1 = field.ptr<float>(iv + 1);
    const double top = r0[iu] + fu * (r0[iu + 1] - r0[iu]);
    const double bot = r1[iu] + fu * (r1[iu + 1] - r1[iu]);
    return top + fv * (bot - top);
  }
};

Texture MakeTexture(double width_mm, double height_mm, double feature_mm, double mm_per_px,
                    std::mt19937& rng) {
  Texture t;
  t.mm_per_texel = std::min(0.1, mm_per_px / 3);
  t.x0_mm = -0.5 * width_mm;
  t.z0_mm = -5.0;
  const int cols = static_cast<int>(width_mm / t.mm_per_texel) + 4;
  const int rows = static_cast<int>((height_mm + 10.0) / t.mm_per_texel) + 4;
  t.field.create(rows, cols, CV_32F);
  std::normal_distribution<float> normal(0.0f, 1.0f);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) t.field.at<float>(r, c) = normal(rng);
  const double sigma = 0.35 * feature_mm / t.mm_per_texel;
  cv::GaussianBlur(t.field, t.field, cv::Size(0, 0), sigma);
  const int box = std::max(1, static_cast<int>(std::lround(mm_per_px / t.mm_per_texel)));
  cv::blur(t.field, t.field, cv::Size(box, box));
  cv::Scalar mean, sd;
  cv::meanStdDev(t.field, mean, sd);
  t.field = (t.field - mean[0]) / std::max(1e-9, sd[0]);
  return t;
}

struct Grain {
  double x_px, y_px, r_px;  // ideal image coordinates
};

class SceneRenderer {
 public:
  SceneRenderer(const Experiment& e, const RenderSettings& s, double mm_per_px, double base_y,
                double axis_x, const CameraGeometry& camera)
      : e_(e), s_(s), mmpp_(mm_per_px), base_y_(base_y), axis_x_(axis_x), camera_(camera) {
    std::mt19937 rng(s.seed);
    const double h0 = e.silo.fill_height_mm.value_or(0.6 * e.silo.height_mm);
    column_tex_ = MakeTexture(e.silo.diameter_mm + 2, h0 + 10, e.grains.diameter_mm, mmpp_, rng);
    piston_tex_ = MakeTexture(e.silo.diameter_mm + 2, e.piston.height_mm + 2, 4.0, mmpp_, rng);
    h0_ = h0;
    r_in_ = 0.5 * e.silo.diameter_mm / mmpp_;
    r_out_ = r_in_ + 2.5 / mmpp_;
    r_ow_ = 0.5 * std::min(30.0, 0.75 * e.silo.diameter_mm) / mmpp_;
    piston_px_ = e.piston.height_mm / mmpp_;
    overweight_px_ = e.piston.overweight_g > 0
                         ? std::min(40.0, 8.0 + e.piston.overweight_g / 20.0) / mmpp_
                         : 0.0;
    plate_px_ = 15.0 / mmpp_;
    // ROI: the tube and plate with a margin, mapped to the recorded image.
    const cv::Size size = camera.image_size();
    double xmin = size.width, xmax = 0;
    const double half = r_out_ + 6.0 / mmpp_;
    for (int k = 0; k <= 40; ++k) {
      const double y = k * (size.height - 1) / 40.0;
      for (double x : {axis_x_ - half, axis_x_ + half}) {
        const cv::Point2d p = camera.ToImage({x, y});
        xmin = std::min(xmin, p.x), xmax = std::max(xmax, p.x);
      }
    }
    roi_ = cv::Rect(cv::Point(std::max(0, static_cast<int>(xmin) - 2), 0),
                    cv::Point(std::min(size.width, static_cast<int>(xmax) + 3), size.height));
    if (s.glass) roi_ = cv::Rect(cv::Point(0, 0), size);  // the background is everywhere
    ideal_.create(roi_.size(), CV_64FC2);
    footprint_.create(roi_.size(), CV_64FC2);
    const double c = std::abs(std::cos(camera.roll_rad())),
                 sn = std::abs(std::sin(camera.roll_rad()));
    for (int v = 0; v < roi_.height; ++v)
      for (int u = 0; u < roi_.width; ++u) {
        const cv::Point2d p =
            camera.ToIdeal({static_cast<double>(u + roi_.x), static_cast<double>(v)});
        ideal_.at<cv::Vec2d>(v, u) = {p.x, p.y};
        const double lambda = 1.0 / camera.LocalScale(p);
        footprint_.at<cv::Vec2d>(v, u) = {lambda * c, lambda * sn};
      }
    std::uniform_real_distribution<double> uni(0, 1);
    for (int i = 0; i < s.streaks; ++i) streak_x_.push_back((uni(rng) * 1.6 - 0.8) * r_in_);
    if (s.glass) {
      // glare of the lamps on the front of the glass: two thin streaks left of the axis
      streak_x_.push_back(-0.55 * r_in_);
      streak_x_.push_back(-0.62 * r_in_);
      const double w_mm = size.width * mmpp_ + 20, h_mm = size.height * mmpp_ + 20;
      background_tex_ = MakeTexture(2 * w_mm, h_mm, 12.0, mmpp_, rng);
      background_tex_.z0_mm = -(size.height - base_y_) * mmpp_ - 10;
    }
    for (int i = 0; i < s.clinging_grains; ++i) {
      const double z = 35.0 + uni(rng) * (h0 - 35.0 + e.piston.height_mm);
      grains_.push_back({axis_x_ + (uni(rng) * 1.8 - 0.9) * r_in_, base_y_ - z / mmpp_,
                         0.5 * e.grains.diameter_mm / mmpp_});
    }
  }

  const cv::Rect& roi() const { return roi_; }

  // Adds weight * scene at column height h and shake (dx, dy) into `acc` (ROI-sized CV_64F).
  void Accumulate(double h_mm, double dx, double dy, double weight, cv::Mat& acc) const {
    const double y_bot = base_y_ - h_mm / mmpp_ + dy;  // piston bottom face
    const double y_top = y_bot - piston_px_;
    const double y_ow = y_top - overweight_px_;
    const double y_base = base_y_ + dy, y_plate = y_base + plate_px_;
    // Plug flow: above the converging zone (about one silo diameter over the base) the column
    // descends as a rigid block with its surface, so its texture translates with the piston; in
    // the zone the wall grains lag behind (stagnant at the base), which stretches the texture.
    // A grain seen at height z started at zeta = z + (h0 - h) w(z), w = min(1, z / Ds).
    const double drained_mm = h0_ - h_mm;
    const double zone_mm = e_.silo.diameter_mm;
    const double clamp_bot = base_y_ - s_.clamp_z_mm / mmpp_;
    const double clamp_top = clamp_bot - s_.clamp_height_mm / mmpp_;
    for (int v = 0; v < roi_.height; ++v) {
      const cv::Vec2d* ip = ideal_.ptr<cv::Vec2d>(v);
      const cv::Vec2d* fp = footprint_.ptr<cv::Vec2d>(v);
      double* out = acc.ptr<double>(v);
      for (int u = 0; u < roi_.width; ++u) {
        const double x = ip[u][0] - axis_x_ - dx, y = ip[u][1];
        const double a = fp[u][0], b = fp[u][1];
        auto below = [&](double edge) {
          return FootprintCdf(edge - y, a, b);
        };  // part above edge row
        auto left = [&](double edge) { return FootprintCdf(edge - x, a, b); };
        // vertical coverages (fractions of the footprint above each boundary row)
        const double c_ow = below(y_ow), c_top = below(y_top), c_bot = below(y_bot);
        const double c_base = below(y_base), c_plate = below(y_plate);
        const double above_base = c_base;
        const double plate = c_plate - c_base, under = 1 - c_plate;
        // lateral coverages
        const double l_out = left(-r_out_), l_in = left(-r_in_), r_in = left(r_in_),
                     r_out = left(r_out_);
        const double inside = r_in - l_in, glass = (l_in - l_out) + (r_out - r_in);
        const double outside = 1 - inside - glass;
        const double x_mm = x * mmpp_;
        // inside the tube, from the top: empty, overweight, piston, column
        const double empty_v = 0.66 - 0.04 * (y / acc.rows);
        double in_v = c_ow * empty_v;
        if (overweight_px_ > 0) {
          const double ow_lat = std::clamp(left(r_ow_) - left(-r_ow_), 0.0, 1.0);
          in_v += (c_top - c_ow) * (ow_lat * 0.22 + (1 - ow_lat) * empty_v);
        } else {
          in_v += (c_top - c_ow) * empty_v;
        }
        // Textures are read at the centre of the part of the pixel each body covers, so a pixel
        // straddling a face sees the texture next to the face, not across it.
        auto part_centre = [&](double top, double bottom) {  // rows; pixel spans y -+ a / 2
          const double lo = std::max(top, y - 0.5 * a), hi = std::min(bottom, y + 0.5 * a);
          return hi > lo ? 0.5 * (lo + hi) : y;
        };
        const double piston_z = (y_bot - part_centre(y_top, y_bot)) * mmpp_;
        in_v += (c_bot - c_top) * (0.84 + 0.02 * piston_tex_.sample(x_mm, piston_z));
        const double col_z = (y_base - part_centre(y_bot, y_base)) * mmpp_;
        const double col_zeta = col_z + drained_mm * std::clamp(col_z / zone_mm, 0.0, 1.0);
        in_v += (c_base - c_bot) * (0.42 + 0.10 * column_tex_.sample(x_mm, col_zeta));
        // the plate's machining marks belong to the rig: they shake with it
        const double plate_v =
            plate * (0.88 + 0.01 * std::sin((y_base - y) * mmpp_ * 7.0)) + under * 0.15;
        double value = inside * (in_v + plate_v) + glass * (above_base * 0.28 + plate_v) +
                       outside * (above_base * 0.50 + plate_v);
        if (s_.glass) {
          // the background (static: it is not on the rig) behind everything not opaque
          const double bg = Background(ip[u][0], y);
          const double wall_edges = std::exp(-0.5 * std::pow((std::abs(x) - r_in_) / 0.6, 2)) +
                                    std::exp(-0.5 * std::pow((std::abs(x) - r_out_) / 0.6, 2));
          const double empty = inside * c_ow + (overweight_px_ > 0 ? 0.0 : inside * (c_top - c_ow));
          value = inside * (in_v - c_ow * empty_v -
                            (overweight_px_ > 0 ? 0.0 : (c_top - c_ow) * empty_v) + plate_v) +
                  empty * 0.92 * bg + glass * (above_base * 0.85 * bg + plate_v) +
                  outside * (above_base * bg + plate_v) -
                  above_base * 0.18 * std::min(1.0, wall_edges);
        }
        for (double sx : streak_x_) {  // reflections: bright, slightly slanted bands on the glass
          const double d = (x - sx - 0.05 * (y - base_y_)) * mmpp_ / 0.8;
          value += inside * above_base * 0.12 * std::exp(-0.5 * d * d);
        }
        for (const Grain& g : grains_) {
          const double d = std::hypot(ip[u][0] - g.x_px - dx, y - g.y_px - dy);
          const double cover = std::clamp(g.r_px - d + 0.5, 0.0, 1.0);
          value += cover * (0.25 - value);
        }
        if (s_.clamp) {
          const double cover = below(clamp_bot) - below(clamp_top);
          value += cover * (0.12 + 0.05 * std::cos((y - clamp_top) * 0.3) - value);
        }
        out[u] += weight * value;
      }
    }
  }

 private:
  // The lab behind the tube in glass mode: blotchy light, grid lines of a panel every 50 mm, a
  // ruler beside the tube and a stand's rod with an arm (ideal-image x, y).
  double Background(double x_px, double y_px) const {
    const double x_mm = (x_px - axis_x_) * mmpp_, z_mm = (base_y_ - y_px) * mmpp_;
    double v = 0.47 + 0.05 * background_tex_.sample(x_mm, z_mm);
    auto line = [](double d_mm, double w_mm) { return std::exp(-0.5 * std::pow(d_mm / w_mm, 2)); };
    const double gx = std::remainder(x_mm + 13.0, 50.0), gz = std::remainder(z_mm - 21.0, 50.0);
    v -= 0.05 * std::max(line(gx, 0.6), line(gz, 0.6));
    const double r_out_mm = r_out_ * mmpp_;
    if (s_.ruler) {
      const double x0 = r_out_mm + 5, x1 = x0 + 10;
      if (x_mm > x0 && x_mm < x1 && z_mm > 0) {
        v = 0.80;
        const double tick = std::abs(std::remainder(z_mm, 1.0));  // mm to the nearest tick
        const double length = std::abs(std::remainder(z_mm, 5.0)) < 0.5 ? 5.0 : 2.5;
        if (x_mm < x0 + length) v -= 0.45 * line(tick, 0.12);
      }
    }
    if (s_.rod) {
      const double xr = -r_out_mm - 35;
      if (std::abs(x_mm - xr) < 6) v = 0.25 + 0.08 * std::cos((x_mm - xr) / 6 * 1.5);
      const double arm_z = s_.rod_arm_mm.value_or(0.75 * e_.silo.height_mm);
      if (x_mm > xr && x_mm < 0.4 * r_out_mm && std::abs(z_mm - arm_z) < 4) v = 0.30;
    }
    return v;
  }

  const Experiment& e_;
  const RenderSettings& s_;
  double mmpp_, base_y_, axis_x_;
  const CameraGeometry& camera_;
  Texture column_tex_, piston_tex_, background_tex_;
  double h0_ = 0, r_in_ = 0, r_out_ = 0, r_ow_ = 0, piston_px_ = 0, overweight_px_ = 0,
         plate_px_ = 0;
  cv::Rect roi_;
  cv::Mat ideal_, footprint_;
  std::vector<double> streak_x_;
  std::vector<Grain> grains_;
};

class FrameWriter {
 public:
  FrameWriter(const std::filesystem::path& out, Codec codec, double fps, cv::Size size)
      : out_(out), codec_(codec) {
    const bool sequence =
        codec == Codec::kPng8 || codec == Codec::kPng16 || codec == Codec::kTiff16;
    temp_ = out.parent_path() / (out.stem().string() + ".partial-" + std::to_string(getpid()) +
                                 out.extension().string());
    if (sequence) {
      std::filesystem::create_directories(temp_);
      return;
    }
    int fourcc = cv::VideoWriter::fourcc('F', 'F', 'V', '1');
    if (codec == Codec::kH264) fourcc = cv::VideoWriter::fourcc('a', 'v', 'c', '1');
    if (codec == Codec::kMjpeg) fourcc = cv::VideoWriter::fourcc('M', 'J', 'P', 'G');
    if (!writer_.open(temp_.string(), cv::CAP_FFMPEG, fourcc, fps, size,
                      {cv::VIDEOWRITER_PROP_IS_COLOR, 0}))
      throw InputError(
          fmt::format("{}: FFmpeg cannot write this codec into this container (use "
                      ".mkv or .avi for ffv1, .mp4/.mkv for h264, .avi for mjpeg)",
                      out.string()));
  }
  bool sixteen_bit() const { return codec_ == Codec::kPng16 || codec_ == Codec::kTiff16; }
  void Write(const cv::Mat& frame) {
    if (writer_.isOpened()) {
      writer_.write(frame);
    } else {
      const char* ext = codec_ == Codec::kTiff16 ? "tif" : "png";
      const auto file = temp_ / fmt::format("frame_{:05d}.{}", index_, ext);
      if (!cv::imwrite(file.string(), frame))
        throw RunError(fmt::format("{}: cannot write the image", file.string()));
    }
    ++index_;
  }
  void Commit() {
    if (writer_.isOpened()) {
      writer_.release();
      CommitTempFile(temp_, out_);
    } else {
      std::filesystem::remove_all(out_);
      std::filesystem::rename(temp_, out_);
    }
  }
  ~FrameWriter() {
    if (writer_.isOpened()) writer_.release();
    std::error_code ec;
    if (std::filesystem::exists(temp_, ec)) std::filesystem::remove_all(temp_, ec);
  }

 private:
  std::filesystem::path out_, temp_;
  Codec codec_;
  cv::VideoWriter writer_;
  int index_ = 0;
};

}  // namespace

Run RenderVideo(const Experiment& e, const Trajectory& traj, const RenderSettings& s,
                const std::filesystem::path& out) {
  const cv::Size size = s.size;
  if (size.width < 32 || size.height < 32)
    throw InputError(fmt::format("render: frame size {}x{} is too small", size.width, size.height));
  const double fps = s.fps ? *s.fps : e.camera.fps.value_or(25.0);
  // Camera: explicit settings, then the experiment's [camera], then fit tube and plate in view.
  const double fit_scale = (e.silo.height_mm + 20.0) / (0.96 * size.height);
  const double mmpp = s.mm_per_px ? *s.mm_per_px : e.camera.mm_per_px.value_or(fit_scale);
  const double base_y =
      s.base_y_px ? *s.base_y_px : e.camera.base_y_px.value_or(size.height - 1 - 16.0 / mmpp);
  const double axis_x =
      s.axis_x_px ? *s.axis_x_px : e.camera.axis_x_px.value_or(0.5 * (size.width - 1));
  const double roll = s.roll_deg ? *s.roll_deg : e.camera.roll_deg;
  const double k1 = s.k1 ? *s.k1 : e.camera.k1;
  if (!(mmpp > 0) || !(fps > 0)) throw InputError("render: mm_per_px and fps must be positive");
  if (base_y < 0 || base_y >= size.height)
    throw InputError(
        fmt::format("render: base_y_px = {:g} lies outside the {}-row frame", base_y, size.height));
  const CameraGeometry camera(size, roll, k1);
  const SceneRenderer scene(e, s, mmpp, base_y, axis_x, camera);

  const double t0 = traj.t_begin() - s.lead_in_s;
  const double duration = s.duration_s ? *s.duration_s : traj.t_end() + s.tail_s - t0;
  const int frames = std::max(1, static_cast<int>(std::floor(duration * fps + 1e-9)));
  std::mt19937 rng(s.seed * 7919u + 17u);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uni(-1.0, 1.0);
  const double phase1 = uni(rng) * kPi, phase2 = uni(rng) * kPi;

  FrameWriter writer(out, s.codec, fps, size);
  const double full = writer.sixteen_bit() ? 65535.0 : 255.0;
  std::vector<double> col_frame, col_t, col_h, col_y, col_base, col_q;
  cv::Mat acc(scene.roi().size(), CV_64F), frame(size, CV_64F), quantised;
  for (int i = 0; i < frames; ++i) {
    const double t_video = i / fps;
    const double t = t0 + t_video;
    const double dx = s.shake_px * (std::sin(2 * kPi * 3.1 * t + phase1) + 0.3 * uni(rng));
    const double dy = s.shake_px * (std::sin(2 * kPi * 4.3 * t + phase2) + 0.3 * uni(rng));
    acc.setTo(0);
    // Motion blur: average sub-exposures spaced well under a pixel of travel.
    const double travel_px = std::abs(traj.dh_dt(t)) * s.exposure / fps / mmpp;
    const int sub =
        s.exposure > 0 ? std::clamp(static_cast<int>(std::ceil(travel_px * 3)), 1, 24) : 1;
    for (int k = 0; k < sub; ++k) {
      const double tk = t + (sub == 1 ? 0.0 : ((k + 0.5) / sub - 0.5) * s.exposure / fps);
      scene.Accumulate(traj.h_mm(tk), dx, dy, 1.0 / sub, acc);
    }
    const double gain = 1.0 + s.flicker * (0.6 * std::sin(2 * kPi * 7.3 * t) + 0.4 * uni(rng));
    frame.setTo(0.50 * gain);
    cv::Mat roi = frame(scene.roi());
    acc.convertTo(roi, CV_64F, gain);
    if (s.blur_sigma_px > 0) cv::GaussianBlur(frame, frame, cv::Size(0, 0), s.blur_sigma_px);
    if (s.vignetting > 0) {  // cos^4-like fall-off: 1 - v r^2, r in half-diagonals
      const cv::Point2d c = ImageCentre(size);
      const double hd2 = std::pow(HalfDiagonal(size), 2);
      for (int v = 0; v < size.height; ++v) {
        double* p = frame.ptr<double>(v);
        for (int u = 0; u < size.width; ++u)
          p[u] *= 1 - s.vignetting * ((u - c.x) * (u - c.x) + (v - c.y) * (v - c.y)) / hd2;
      }
    }
    frame *= full;
    if (s.noise_sigma > 0) {
      const double sigma = s.noise_sigma * full / 255.0;
      for (int v = 0; v < size.height; ++v) {
        double* p = frame.ptr<double>(v);
        for (int u = 0; u < size.width; ++u) p[u] += sigma * normal(rng);
      }
    }
    frame.convertTo(quantised, writer.sixteen_bit() ? CV_16U : CV_8U);  // rounds and saturates
    writer.Write(quantised);
    col_frame.push_back(i);
    col_t.push_back(t_video);
    const double h = traj.h_mm(t);
    col_h.push_back(h);
    col_y.push_back(base_y - h / mmpp + dy);
    col_base.push_back(base_y + dy);
    col_q.push_back(-e.grains_per_mm() * traj.dh_dt(t));
  }
  writer.Commit();

  Run truth;
  truth.name = out.stem().string() + "_truth";
  truth.kind = "truth";
  truth.add("frame", col_frame, "frame index", "1");
  truth.add("t_s", col_t, "time of the frame in the video");
  truth.add("h_mm", col_h, "column height (piston bottom above the base) rendered");
  truth.add("piston_y_px", col_y, "ideal-image row of the piston's bottom face on the axis", "px");
  truth.add("base_y_px", col_base, "ideal-image row of the base plate's top surface", "px");
  truth.add("Q_per_s", col_q, "-(rho_b/m) A_s dh/dt of the trajectory");
  truth.numbers = {{"mm_per_px", mmpp},
                   {"base_y_px", base_y},
                   {"axis_x_px", axis_x},
                   {"roll_deg", roll},
                   {"k1", k1},
                   {"fps", fps},
                   {"noise_sigma", s.noise_sigma},
                   {"blur_sigma_px", s.blur_sigma_px},
                   {"exposure", s.exposure},
                   {"flicker", s.flicker},
                   {"shake_px", s.shake_px},
                   {"trajectory_t0_s", t0}};
  truth.info["video"] = out.string();
  truth.files["experiment.toml"] = e.source_text;
  return truth;
}

}  // namespace silotwin::vision
