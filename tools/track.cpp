// silotwin track VIDEO... --experiment experiment.toml -o RUN.h5 [--csv RUN.csv]: the piston in
// each video -> h(t), Q(t) (one measurement run per video), plus their average as Q against h when
// several videos are given; --inspect draws frame 0's scene instead, --overlay the track.
#include <cstdio>
#include <memory>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/vision/flow_rate.hpp"
#include "silotwin/vision/overlay.hpp"
#include "silotwin/vision/track.hpp"

namespace silotwin::cli {

namespace {
struct TrackArgs {
  std::vector<std::string> videos;
  std::string experiment, output, csv;
  double h_step_mm = 1.0;
  std::optional<double> piston_y_px, axis_x_px;
  std::string roi, overlay;
  bool inspect = false;
  int max_frames = 0;
  double max_row_scatter_px = vision::kTrustedRowScatterPx;
};
cv::Rect ParseRoi(const std::string& text) {
  int x = 0, y = 0, w = 0, h = 0;
  char tail = 0;
  if (std::sscanf(text.c_str(), "%d,%d,%d,%d%c", &x, &y, &w, &h, &tail) != 4 || x < 0 || y < 0 ||
      w < 8 || h < 8)
    throw InputError(fmt::format("--roi {}: expected X,Y,W,H in pixels (W, H at least 8)", text));
  return {x, y, w, h};
}
}  // namespace

CommandRunner SetupTrack(CLI::App& cmd) {
  auto a = std::make_shared<TrackArgs>();
  cmd.add_option("videos", a->videos, "video files (mp4/avi/mkv) or folders of numbered PNG/TIFF")
      ->required();
  cmd.add_option("-e,--experiment", a->experiment, "experiment file (experiment.toml)")->required();
  cmd.add_option("-o,--output", a->output, "time-series HDF5 file to write")->required();
  cmd.add_option("--csv", a->csv, "also write the (first) measurement run as CSV");
  cmd.add_option("--h-step-mm", a->h_step_mm, "h grid step of the average of several videos")
      ->check(CLI::PositiveNumber);
  cmd.add_option("--piston-y-px", a->piston_y_px,
                 "approximate row of the piston's bottom face in frame 0 (if detection fails)");
  cmd.add_option("--roi", a->roi, "X,Y,W,H: the region of the frame holding the tube (pixels)");
  cmd.add_option("--axis-x", a->axis_x_px, "column of the tube's axis (ideal image, pixels)");
  cmd.add_flag(
      "--inspect", a->inspect,
      "draw what frame 0's scene search found on the first frame into -o (a PNG) and stop");
  cmd.add_option("--overlay", a->overlay,
                 "also write the (first) video with the faces, base row and h(t) drawn (.mp4)");
  cmd.add_option("--max-frames", a->max_frames, "track at most this many frames per video");
  cmd.add_option("--max-row-scatter-px", a->max_row_scatter_px,
                 "exit 1 when the piston's rows scatter by more than this about a smooth motion "
                 "while it moves (default 0.1, the tracker's worst bar); raise it for a piston "
                 "that moves in jerks from frame to frame (stick-slip), which scatters by itself")
      ->check(CLI::PositiveNumber);
  cmd.footer(
      "Examples:\n"
      "  silotwin track run1.mp4 --experiment experiment.toml -o run1.h5 --csv run1.csv\n"
      "  silotwin track rep*.mkv --experiment experiment.toml -o condition.h5\n"
      "  silotwin track --inspect run1.mp4 -e experiment.toml -o frame0.png\n"
      "  silotwin track run1.mp4 -e experiment.toml -o run1.h5 --roi 400,0,200,1024 --overlay "
      "run1_overlay.mp4\n"
      "The piston is found by its two straight horizontal faces (their distance to their width "
      "is [piston] height_mm to diameter_mm), the base by the plate's edge below the column. "
      "[camera] mm_per_px and base_y_px are used as given; where the image disagrees a warning "
      "gives both numbers. Without them the scale comes from the piston's faces and h = 0 from "
      "the base plate's edge; the log states the calibration and its uncertainty. Each frame has "
      "a confidence and flags (not tracked, low confidence, moving up, a jump, a face hidden: h "
      "then carried by the other face); the log gives the share of flagged frames and the "
      "edge-fit residual. Exit 1 (outputs written) when a video has no trustworthy track: over "
      "10 % of its frames not tracked or of low confidence, over 2 % moving implausibly, or rows "
      "scattering by more than --max-row-scatter-px about a smooth motion while moving. A "
      "truncated video is tracked up to the damage (a warning names the frame). Columns: frame, "
      "t_s, piston_y_px, piston_y_err_px, base_shift_px, h_mm, Q_per_s, Q_err_per_s, "
      "Q_half_window, quality, confidence, flags (legend in the run's info). Several videos add a "
      "run 'average' (h_mm, Q_per_s, Q_std_per_s, Q_sem_per_s, n_repeats).");
  return [a]() {
    const Experiment e = LoadExperiment(a->experiment);
    auto options = [&] {
      vision::TrackOptions opt;
      opt.piston_y_hint_px = a->piston_y_px;
      opt.max_frames = a->max_frames;
      opt.axis_x_px = a->axis_x_px;
      if (!a->roi.empty()) opt.roi = ParseRoi(a->roi);
      return opt;
    };
    if (a->inspect) {
      if (a->videos.size() != 1) throw InputError("--inspect: give one video");
      const auto r = vision::InspectFirstFrame(a->videos.front(), e, options(), a->output);
      for (const std::string& w : r.warnings) spdlog::warn("{}", w);
      spdlog::info("{}: {}; drawn on frame 0 in {}", a->videos.front(), r.calibration.Summary(),
                   a->output);
      return kExitOk;
    }
    std::vector<Run> runs;
    std::vector<std::string> untrusted;
    for (const std::string& v : a->videos) {
      const vision::TrackResult tr = vision::TrackVideo(v, e, options());
      if (!tr.damage.empty()) spdlog::warn("{}", tr.damage);
      for (const std::string& w : tr.warnings) spdlog::warn("{}", w);
      std::string name = std::filesystem::path(v).stem().string();
      for (const Run& r : runs)
        if (r.name == name) name += fmt::format("_{}", runs.size());
      Run run = vision::MakeMeasurementRun(tr, e, name);
      run.stamp(Provenance::Current());
      spdlog::info("{}: {} frames ({} timestamps); {}", v, run.rows(), tr.timestamps_from,
                   tr.calibration.Summary());
      spdlog::info("{}: start at frame {:g}, end at frame {:g}; h noise {:.4f} mm", v,
                   run.numbers["start_frame"], run.numbers["end_frame"], run.numbers["h_noise_mm"]);
      spdlog::info(
          "{}: {:.3f} s: frame 0's scene {:.3f} s, decoding {:.3f} s, per-frame registration "
          "{:.3f} s, refinement {:.3f} s",
          v, tr.wall_seconds, tr.setup_seconds, tr.decode_seconds, tr.frame_work_seconds,
          tr.refine_seconds);
      spdlog::info("{}: registration model: {}; exposure {:.2f}", v, tr.model, tr.exposure);
      spdlog::info("{}: {}", v, vision::FlagSummary(run));
      if (std::string why = vision::TrustProblem(run, a->max_row_scatter_px); !why.empty())
        untrusted.push_back(fmt::format("{}: no trustworthy track: {}", v, why));
      if (!a->overlay.empty() && runs.empty()) {
        vision::WriteOverlayVideo(v, e, tr, run, a->overlay);
        spdlog::info("{}: overlay in {}", v, a->overlay);
      }
      runs.push_back(std::move(run));
    }
    if (runs.size() >= 2) {
      Run avg = vision::AverageRepeats(runs, a->h_step_mm, "average");
      avg.stamp(Provenance::Current());
      runs.push_back(std::move(avg));
    }
    WriteRuns(a->output, runs);
    if (!a->csv.empty()) WriteCsv(a->csv, runs.front());
    spdlog::info("wrote {} run(s) to {}", runs.size(), a->output);
    // The outputs are written (nothing is lost, every frame flagged), but the run failed.
    for (const std::string& u : untrusted) spdlog::error("{}", u);
    return untrusted.empty() ? kExitOk : kExitRunFailure;
  };
}

}  // namespace silotwin::cli
