// silotwin render: synthetic experiment videos from a given h(t) with exact ground truth.
#include <cstdio>
#include <memory>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/vision/render.hpp"

namespace silotwin::cli {

namespace {
struct RenderArgs {
  std::string experiment, trajectory, run, output, truth, codec = "ffv1", size = "640x512";
  double forced_rise = -1;
  vision::RenderSettings s;
  std::optional<double> mm_per_px, base_y_px, roll_deg, k1, fps;
};
}  // namespace

CommandRunner SetupRender(CLI::App& cmd) {
  auto a = std::make_shared<RenderArgs>();
  cmd.add_option("-e,--experiment", a->experiment, "experiment file (apparatus and camera)")
      ->required();
  cmd.add_option("-t,--trajectory", a->trajectory,
                 "h(t): CSV or time-series HDF5 with t_s and h_mm (or piston_z_mm)");
  cmd.add_option("--run", a->run, "run of the HDF5 trajectory file (default: the first with h)");
  cmd.add_option("--forced-rise", a->forced_rise,
                 "no trajectory: a model forced discharge whose Q rises by this fraction");
  cmd.add_option("-o,--output", a->output, "video (.mkv/.avi/.mp4) or folder (png/tiff codecs)")
      ->required();
  cmd.add_option("--truth", a->truth, "ground truth to write (.csv or .h5)")->required();
  cmd.add_option("--codec", a->codec, "ffv1 (lossless), h264, mjpeg, png, png16, tiff16");
  cmd.add_option("--size", a->size, "frame size WxH");
  cmd.add_option("--mm-per-px", a->mm_per_px, "scale (default: the experiment's, else fitted)");
  cmd.add_option("--base-y-px", a->base_y_px, "ideal row of the base (default: experiment's)");
  cmd.add_option("--roll-deg", a->roll_deg, "camera roll (default: experiment's)");
  cmd.add_option("--k1", a->k1, "radial distortion (default: experiment's)");
  cmd.add_option("--fps", a->fps, "frame rate (default: experiment's, else 25)");
  cmd.add_option("--noise", a->s.noise_sigma, "Gaussian noise, gray levels of 255");
  cmd.add_option("--blur", a->s.blur_sigma_px, "defocus blur sigma, px");
  cmd.add_option("--exposure", a->s.exposure, "motion blur: exposure / frame period (0..1)");
  cmd.add_option("--flicker", a->s.flicker, "relative lighting flicker amplitude");
  cmd.add_flag("--clamp", a->s.clamp, "a clamp of the lab stand in front of the tube");
  cmd.add_option("--clamp-z-mm", a->s.clamp_z_mm, "height of the clamp's lower edge");
  cmd.add_option("--streaks", a->s.streaks, "number of reflection streaks on the glass");
  cmd.add_option("--clinging-grains", a->s.clinging_grains, "grains stuck to the front glass");
  cmd.add_option("--shake", a->s.shake_px, "rig shake amplitude, px");
  cmd.add_option("--lead-in-s", a->s.lead_in_s, "seconds at rest before the trajectory");
  cmd.add_option("--tail-s", a->s.tail_s, "seconds at rest after it");
  cmd.add_option("--seed", a->s.seed, "random seed (texture, noise)");
  cmd.footer(
      "Examples:\n"
      "  silotwin render -e experiment.toml --forced-rise 0.5 -o clean.mkv --truth clean.csv\n"
      "  silotwin render -e experiment.toml -t dem_run.h5 --codec h264 --noise 6 -o run.mp4 "
      "--truth run_truth.h5 --size 1280x1024\n"
      "The truth holds frame, t_s, h_mm, piston_y_px, base_y_px and Q_per_s of every frame.");
  return [a]() {
    const Experiment e = LoadExperiment(a->experiment);
    int w = 0, h = 0;
    if (std::sscanf(a->size.c_str(), "%dx%d", &w, &h) != 2 || w < 32 || h < 32)
      throw InputError(fmt::format("--size {}: expected WxH, at least 32x32", a->size));
    vision::RenderSettings s = a->s;
    s.size = {w, h};
    s.codec = vision::ParseCodec(a->codec);
    s.mm_per_px = a->mm_per_px;
    s.base_y_px = a->base_y_px;
    s.roll_deg = a->roll_deg;
    s.k1 = a->k1;
    s.fps = a->fps;
    if (a->trajectory.empty() == (a->forced_rise < 0))
      throw InputError("render: give either --trajectory FILE or --forced-rise R");
    const vision::Trajectory traj =
        a->trajectory.empty() ? vision::Trajectory::ForcedDischarge(e, 0.0, a->forced_rise)
                              : vision::Trajectory::Load(a->trajectory, a->run);
    Run truth = vision::RenderVideo(e, traj, s, a->output);
    truth.stamp(Provenance::Current());
    const std::string ext = std::filesystem::path(a->truth).extension().string();
    if (ext == ".h5" || ext == ".hdf5")
      WriteRuns(a->truth, {truth});
    else
      WriteCsv(a->truth, truth);
    spdlog::info("rendered {} frames to {}; truth in {}", truth.rows(), a->output, a->truth);
    return kExitOk;
  };
}

}  // namespace silotwin::cli
