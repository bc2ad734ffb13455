#include "silotwin/vision/track.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <limits>
#include <mutex>
#include <thread>

#include <fmt/format.h>

#include "silotwin/core/error.hpp"
#include "silotwin/core/progress.hpp"
#include "silotwin/core/statistics.hpp"

namespace silotwin::vision {

namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

// Bounded queue between the decoding thread and the tracker.
class FrameQueue {
 public:
  void Push(Frame f) {
    std::unique_lock lock(m_);
    not_full_.wait(lock, [&] { return q_.size() < 6; });
    q_.push_back(std::move(f));
    not_empty_.notify_one();
  }
  void Close() {
    std::lock_guard lock(m_);
    closed_ = true;
    not_empty_.notify_all();
  }
  bool Pop(Frame& f) {
    std::unique_lock lock(m_);
    not_empty_.wait(lock, [&] { return !q_.empty() || closed_; });
    if (q_.empty()) return false;
    f = std::move(q_.front());
    q_.pop_front();
    not_full_.notify_one();
    return true;
  }

 private:
  std::mutex m_;
  std::condition_variable not_full_, not_empty_;
  std::deque<Frame> q_;
  bool closed_ = false;
};

}  // namespace

std::string SceneCalibration::Summary() const {
  std::string s =
      fmt::format("scale {:.5f} +- {:.5f} mm/px ({})", mm_per_px, mm_per_px_sigma, scale_source);
  if (scale_from_piston > 0)
    s += fmt::format("; piston faces -> {:.5f} +- {:.5f} mm/px", scale_from_piston,
                     scale_from_piston_sigma);
  s += fmt::format("; base at row {:.3f} +- {:.3f} ({})", base_y_px, base_y_sigma_px, base_source);
  if (base_source == "experiment" && std::isfinite(image_base_y_px))
    s += fmt::format(", plate edge seen at {:.3f}", image_base_y_px);
  s += fmt::format("; axis at column {:.2f}, piston {:.1f} px wide", axis_x_px, piston_width_px);
  return s;
}

double ForEachFrame(VideoSource& source, int limit, bool pipelined,
                    const std::function<void(const Frame&)>& consume) {
  if (limit <= 0) limit = std::numeric_limits<int>::max();
  double decode_seconds = 0;
  int n = 0;
  if (!pipelined) {
    Frame f;
    while (n < limit) {
      const auto t0 = Clock::now();
      if (!source.Read(f)) break;
      decode_seconds += Seconds(Clock::now() - t0);
      consume(f);
      ++n;
    }
    return decode_seconds;
  }
  FrameQueue queue;
  std::thread decoder([&] {
    Frame f;
    for (int k = 0; k < limit; ++k) {
      const auto t0 = Clock::now();
      if (!source.Read(f)) break;
      decode_seconds += Seconds(Clock::now() - t0);
      queue.Push(std::move(f));
    }
    queue.Close();
  });
  Frame f;
  while (queue.Pop(f)) consume(f);
  decoder.join();
  return decode_seconds;
}

std::unique_ptr<PistonTracker> StartTracker(const std::filesystem::path& video, const Experiment& e,
                                            const TrackOptions& opt,
                                            std::unique_ptr<VideoSource>& source) {
  source = VideoSource::Open(video, e.camera.fps);
  Frame first;
  if (!source->Read(first))
    throw InputError(source->damage().empty() ? fmt::format("{}: no frames", video.string())
                                              : source->damage());
  auto tracker = PistonTracker::Create(e, opt);
  tracker->Init(first, source->max_value(), video.string());
  return tracker;
}

TrackResult TrackVideo(const std::filesystem::path& video, const Experiment& e,
                       const TrackOptions& opt) {
  const auto wall_start = Clock::now();
  std::unique_ptr<VideoSource> source;
  const auto tracker = StartTracker(video, e, opt, source);
  Progress progress("track " + video.filename().string(),
                    static_cast<std::size_t>(std::max(0, source->announced_frames())));
  std::size_t n = 1;
  const double decode_seconds = ForEachFrame(*source, opt.max_frames > 0 ? opt.max_frames - 1 : 0,
                                             opt.pipelined, [&](const Frame& f) {
                                               tracker->Update(f);
                                               progress.update(static_cast<double>(++n));
                                             });
  tracker->Refine();
  TrackResult result = std::move(tracker->MutableResult());
  result.video = video;
  result.damage = source->damage();
  result.timestamps_from = source->timestamps_from();
  result.decode_seconds = decode_seconds;
  result.wall_seconds = Seconds(Clock::now() - wall_start);
  return result;
}

namespace {

// Implausible motion, in rows of the ideal image relative to the base (shake removed): a rise
// beyond the tracking noise (the piston only descends), or a descent in one frame beyond ten
// times the apparatus's unforced Beverloo descent (forced flow rises by tens of percent, not
// tenfold).
void FlagImplausibleMotion(const TrackResult& tr, const Experiment& e, double mm_per_px,
                           std::vector<int>& flags) {
  const double q = e.beverloo_flow_per_s();
  const double v_max_px_s = 10.0 * (q > 0 ? q / e.grains_per_mm() : 50.0) / mm_per_px;
  int prev = -1;
  for (std::size_t i = 0; i < tr.frames.size(); ++i) {
    const TrackedFrame& f = tr.frames[i];
    if (!std::isfinite(f.piston_y_px) || (flags[i] & kLowQuality)) continue;
    if (prev >= 0) {
      const TrackedFrame& p = tr.frames[static_cast<std::size_t>(prev)];
      const double descent = (f.piston_y_px - f.base_shift_px) - (p.piston_y_px - p.base_shift_px);
      const double noise = std::hypot(f.piston_y_err_px, p.piston_y_err_px);
      if (descent < -std::max(0.3, 5 * noise)) flags[i] |= kMovingUp;
      if (descent > v_max_px_s * std::max(f.t_s - p.t_s, 1e-6) + 1.0) flags[i] |= kJump;
    }
    prev = static_cast<int>(i);
  }
}

// The rows' scatter about a smooth motion while the piston moves (between the start and the
// end, trusted frames only), px: third differences of four consecutive frames cancel any
// quadratic motion, var = 20 sigma^2, sigma from their median |value| (robust). NaN where fewer
// than 10. The piston's motion is smooth (Q changes over seconds, not frames), so this is a lower
// bound of the rows' error that the data measure themselves, whatever the registration claims.
double MovingRowScatter(const std::vector<double>& y, const std::vector<double>& flags) {
  constexpr int kStill = kBeforeStart | kAfterEnd | kUntrusted;
  std::vector<double> d3;
  for (std::size_t k = 0; k + 3 < y.size(); ++k) {
    bool ok = true;
    for (std::size_t j = k; j < k + 4; ++j) ok = ok && !(static_cast<int>(flags[j]) & kStill);
    if (ok) d3.push_back(std::abs(y[k + 3] - 3 * y[k + 2] + 3 * y[k + 1] - y[k]));
  }
  if (d3.size() < 10) return kNaN;
  std::nth_element(d3.begin(), d3.begin() + static_cast<long>(d3.size() / 2), d3.end());
  return 1.4826 * d3[d3.size() / 2] / std::sqrt(20.0);
}

}  // namespace

Run MakeMeasurementRun(const TrackResult& tr, const Experiment& e, const std::string& name,
                       const FlowOptions& flow_options) {
  const auto& cal = tr.calibration;
  const std::size_t n = tr.frames.size();
  std::vector<double> frame(n), t(n), y(n), yerr(n), bshift(n), h(n), quality(n), conf(n);
  // base_shift_px is measured from frame 0. A base row from the experiment file is the rig at
  // rest, the centre of any shake, so h is measured from the base's median displacement; an
  // inferred base row is frame 0's own.
  double rest_shift = 0;
  if (cal.base_source == "experiment" && n > 0) {
    std::vector<double> shifts;
    for (const TrackedFrame& f : tr.frames) shifts.push_back(f.base_shift_px);
    std::nth_element(shifts.begin(), shifts.begin() + static_cast<long>(n / 2), shifts.end());
    rest_shift = shifts[n / 2];
  }
  std::vector<int> tracker_flags(n, 0);
  for (std::size_t i = 0; i < n; ++i) {
    const TrackedFrame& f = tr.frames[i];
    frame[i] = f.frame;
    t[i] = f.t_s;
    y[i] = f.piston_y_px;
    yerr[i] = f.piston_y_err_px;
    bshift[i] = f.base_shift_px;
    h[i] = (cal.base_y_px + f.base_shift_px - rest_shift - f.piston_y_px) * cal.mm_per_px;
    quality[i] = f.inlier_fraction;
    conf[i] = f.confidence;
    int& fl = tracker_flags[i];
    if (!std::isfinite(y[i]))
      fl |= kNotTracked;
    else if (f.confidence < 0.5)
      fl |= kLowQuality;
    if (std::isfinite(y[i]) && !f.bottom_visible) fl |= kBottomHidden;
    if (std::isfinite(y[i]) && !f.top_visible) fl |= kTopHidden;
  }
  FlagImplausibleMotion(tr, e, cal.mm_per_px, tracker_flags);
  // Q from the trusted frames only: an implausible row would bend the local fits around it.
  std::vector<double> h_trusted = h;
  for (std::size_t i = 0; i < n; ++i)
    if (tracker_flags[i] & kUntrusted) h_trusted[i] = kNaN;
  const double rel = cal.mm_per_px_sigma / cal.mm_per_px;
  const FlowEstimate flow = EstimateFlowRate(t, h_trusted, e.grains_per_mm(), rel, flow_options);
  const DischargePhases phases = DetectPhases(t, h_trusted, flow, flow.h_noise_mm);
  std::vector<double> flags(n);
  for (std::size_t i = 0; i < n; ++i) flags[i] = phases.flags[i] | tracker_flags[i];
  Run run;
  run.name = name;
  run.kind = "measurement";
  run.add("frame", frame, "frame index in the video", "1");
  run.add("t_s", t, "frame time (" + tr.timestamps_from + ")");
  run.add("piston_y_px", y, "ideal-image row of the piston's bottom face on the tube axis", "px");
  run.add("piston_y_err_px", yerr, "standard error of piston_y_px from the registration", "px");
  run.add("base_shift_px", bshift, "displacement of the base plate since frame 0 (shake)", "px");
  run.add("h_mm", h, "column height: piston bottom above the base");
  run.add("Q_per_s", flow.Q_per_s, "flow rate -(rho_b/m) A_s dh/dt");
  run.add("Q_err_per_s", flow.Q_err_per_s, "standard uncertainty of Q (noise, window bias, scale)");
  run.add("Q_half_window", flow.half_window, "frames each side in the local quadratic fit", "1");
  run.add("quality", quality, "fraction of the piston window's rows that fit the reference", "1");
  run.add("confidence", conf, "0..1: rows that fit, lowered by a poor fit or a hidden face", "1");
  run.add("flags", flags, FlagLegend(), "1");
  run.files["experiment.toml"] = e.source_text;
  run.info["video"] = tr.video.string();
  run.info["timestamps_from"] = tr.timestamps_from;
  run.info["calibration"] = cal.Summary();
  run.info["registration_model"] = tr.model;
  run.info["flags"] = FlagLegend();
  if (!tr.warnings.empty()) {
    std::string w;
    for (const std::string& s : tr.warnings) w += (w.empty() ? "" : "\n") + s;
    run.info["warnings"] = w;
  }
  if (!tr.damage.empty()) run.info["damage"] = tr.damage;
  run.numbers["mm_per_px"] = cal.mm_per_px;
  run.numbers["mm_per_px_sigma"] = cal.mm_per_px_sigma;
  run.numbers["scale_from_piston_mm_per_px"] = cal.scale_from_piston;
  run.numbers["base_y_px"] = cal.base_y_px;
  run.numbers["base_y_sigma_px"] = cal.base_y_sigma_px;
  run.numbers["axis_x_px"] = cal.axis_x_px;
  run.numbers["h_noise_mm"] = flow.h_noise_mm;
  run.numbers["start_frame"] = phases.start_frame;
  run.numbers["end_frame"] = phases.end_frame;
  run.numbers["edge_fit_residual"] = tr.edge_fit_residual;
  std::vector<double> y_on_base(n);  // shake removed
  for (std::size_t i = 0; i < n; ++i) y_on_base[i] = y[i] - bshift[i];
  run.numbers["moving_row_scatter_px"] = MovingRowScatter(y_on_base, flags);
  int flagged = 0;
  for (int f : tracker_flags) flagged += f != 0;
  run.numbers["flagged_share"] = n ? flagged / static_cast<double>(n) : 0.0;
  return run;
}

namespace {
struct FlagCounts {
  int frames = 0, not_tracked = 0, low = 0, implausible = 0, hidden = 0, flagged = 0;
};
FlagCounts CountFlags(const Run& run) {
  FlagCounts c;
  for (double v : run.at("flags").values) {
    const int f = static_cast<int>(v);
    ++c.frames;
    c.not_tracked += (f & kNotTracked) != 0;
    c.low += (f & kLowQuality) != 0;
    c.implausible += (f & (kMovingUp | kJump)) != 0;
    c.hidden += (f & (kBottomHidden | kTopHidden)) != 0;
    c.flagged += (f & (kUntrusted | kBottomHidden | kTopHidden)) != 0;
  }
  return c;
}
}  // namespace

std::string TrustProblem(const Run& run, double max_row_scatter_px) {
  const FlagCounts c = CountFlags(run);
  if (c.frames == 0) return "no frames";
  const double share = 1.0 / c.frames;
  if (c.not_tracked * share > 0.1)
    return fmt::format("the piston was not found in {} of {} frames", c.not_tracked, c.frames);
  if (c.implausible * share > 0.02)
    return fmt::format(
        "{} of {} frames move physically implausibly (the piston rising, or jumping further "
        "than the flow allows): the track follows something else than the piston",
        c.implausible, c.frames);
  if (c.low * share > 0.1)
    return fmt::format("{} of {} frames fit the piston's profile poorly (confidence under 0.5)",
                       c.low, c.frames);
  // the tracker is good for 0.1 px with flicker, blur or distortion; rows that scatter by more
  // about the smooth motion of a discharging piston follow something else as well
  const auto scatter = run.numbers.find("moving_row_scatter_px");
  if (scatter != run.numbers.end() && scatter->second > max_row_scatter_px)
    return fmt::format(
        "the piston's rows scatter by {:.2f} px from frame to frame about a smooth motion while "
        "it moves (over --max-row-scatter-px {}; the tracker is good for {} px): the "
        "registration follows the piston's surroundings or the video's noise, or the piston "
        "itself moves in jerks (stick-slip), which needs a higher --max-row-scatter-px",
        scatter->second, max_row_scatter_px, kTrustedRowScatterPx);
  return "";
}

std::string FlagSummary(const Run& run) {
  const FlagCounts c = CountFlags(run);
  const auto it = run.numbers.find("moving_row_scatter_px");
  const double scatter = it != run.numbers.end() ? it->second : kNaN;
  const double pc = c.frames ? 100.0 / c.frames : 0.0;
  return fmt::format(
      "flagged {:.1f} % of {} frames (not tracked {}, low confidence {}, implausible motion {}, "
      "a face hidden {}); edge-fit residual {:.1f} % of the bottom face's contrast; rows scatter "
      "{:.3f} px about a smooth motion while moving",
      c.flagged * pc, c.frames, c.not_tracked, c.low, c.implausible, c.hidden,
      100 * run.numbers.at("edge_fit_residual"), scatter);
}

}  // namespace silotwin::vision
