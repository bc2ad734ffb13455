// silotwin render: synthetic experiment videos from a given h(t) with exact ground truth.
#include <cstdio>
#include <memory>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <opencv2/imgcodecs.hpp>

#include "commands.hpp"
#include "silotwin/core/atomic_file.hpp"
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
  std::string checkerboard, board_at;  // checkerboard mode (calibrate-camera's test bench)
  double square_mm = 5;
};

// `render --checkerboard WxH`: one still image of a board through the camera model, the true
// corners (recorded image) as the truth CSV.
int RenderBoard(const RenderArgs& a, cv::Size size) {
  vision::CheckerboardSettings s;
  s.size = size;
  s.board = vision::BoardSpec::Parse(a.checkerboard, a.square_mm, "--checkerboard");
  std::optional<Experiment> e;
  if (!a.experiment.empty()) e = LoadExperiment(a.experiment);
  const auto from_experiment = [&](std::optional<double> given, auto key) -> std::optional<double> {
    if (given) return given;
    if (e) return key(*e);
    return std::nullopt;
  };
  const auto mmpp =
      from_experiment(a.mm_per_px, [](const Experiment& x) { return x.camera.mm_per_px; });
  if (!mmpp)
    throw InputError("render --checkerboard: give --mm-per-px (or an experiment with one)");
  s.mm_per_px = *mmpp;
  s.roll_deg = a.roll_deg.value_or(e ? e->camera.roll_deg : 0.0);
  s.k1 = a.k1.value_or(e ? e->camera.k1 : 0.0);
  s.noise_sigma = a.s.noise_sigma;
  s.blur_sigma_px = a.s.blur_sigma_px;
  s.seed = a.s.seed;
  const cv::Point2d extent =
      cv::Point2d(s.board.inner_corners.width - 1, s.board.inner_corners.height - 1) *
      (s.board.square_mm / s.mm_per_px);
  s.origin_px = 0.5 * (cv::Point2d(size.width - 1, size.height - 1) - extent);
  if (!a.board_at.empty() &&
      std::sscanf(a.board_at.c_str(), "%lf,%lf", &s.origin_px.x, &s.origin_px.y) != 2)
    throw InputError(fmt::format("--board-at {}: expected X,Y (ideal-image px)", a.board_at));
  const vision::RenderedBoard board = vision::RenderCheckerboard(s);
  // imwrite picks the format from the extension, so the temporary file keeps it.
  const std::filesystem::path out = a.output;
  std::filesystem::path temp = TempPathFor(out);
  temp += out.extension();
  if (!cv::imwrite(temp.string(), board.image))
    throw InputError(fmt::format("{}: cannot write the image (use .png or .tif)", out.string()));
  CommitTempFile(temp, out);
  if (!a.truth.empty()) {
    std::string csv = "ix,iy,x_px,y_px\n";
    const int nx = s.board.inner_corners.width;
    for (std::size_t k = 0; k < board.corners.size(); ++k)
      csv += fmt::format("{},{},{:.6f},{:.6f}\n", static_cast<int>(k) % nx,
                         static_cast<int>(k) / nx, board.corners[k].x, board.corners[k].y);
    WriteFileAtomically(a.truth, csv);
  }
  spdlog::info("rendered a {} board to {}", a.checkerboard, out.string());
  return kExitOk;
}
}  // namespace

CommandRunner SetupRender(CLI::App& cmd) {
  auto a = std::make_shared<RenderArgs>();
  cmd.add_option("-e,--experiment", a->experiment, "experiment file (apparatus and camera)");
  cmd.add_option("-t,--trajectory", a->trajectory,
                 "h(t): CSV or time-series HDF5 with t_s and h_mm (or piston_z_mm)");
  cmd.add_option("--run", a->run, "run of the HDF5 trajectory file (default: the first with h)");
  cmd.add_option("--forced-rise", a->forced_rise,
                 "no trajectory: a model forced discharge whose Q rises by this fraction");
  cmd.add_option("-o,--output", a->output,
                 "video (.mkv/.avi/.mp4) or folder (png/tiff codecs); an image for --checkerboard")
      ->required();
  cmd.add_option("--truth", a->truth,
                 "ground truth to write (.csv or .h5; the corners for a board)");
  cmd.add_option("--checkerboard", a->checkerboard,
                 "render one image of a board with these inner corners (WxH) instead of a video");
  cmd.add_option("--square-mm", a->square_mm, "--checkerboard: side of a square, mm");
  cmd.add_option("--board-at", a->board_at,
                 "--checkerboard: ideal-image X,Y of the top-left inner corner (default: centred)");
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
  cmd.add_option("--clamp-height-mm", a->s.clamp_height_mm, "the clamp's height");
  cmd.add_option("--streaks", a->s.streaks, "number of reflection streaks on the glass");
  cmd.add_option("--clinging-grains", a->s.clinging_grains, "grains stuck to the front glass");
  cmd.add_option("--shake", a->s.shake_px, "rig shake amplitude, px");
  cmd.add_flag("--glass", a->s.glass,
               "a lab video's look: transparent glass tube, background through it, glare");
  cmd.add_flag("--ruler", a->s.ruler, "--glass: a ruler beside the tube");
  cmd.add_flag("--rod", a->s.rod, "--glass: a lab stand's rod and arm behind the tube");
  cmd.add_option("--rod-arm-mm", a->s.rod_arm_mm, "--rod: height of its arm above the base");
  cmd.add_option("--vignetting", a->s.vignetting, "relative loss of light in the corners (0..1)");
  cmd.add_option("--lead-in-s", a->s.lead_in_s, "seconds at rest before the trajectory");
  cmd.add_option("--tail-s", a->s.tail_s, "seconds at rest after it");
  cmd.add_option("--seed", a->s.seed, "random seed (texture, noise)");
  cmd.footer(
      "Examples:\n"
      "  silotwin render -e experiment.toml --forced-rise 0.5 -o clean.mkv --truth clean.csv\n"
      "  silotwin render -e experiment.toml -t dem_run.h5 --codec h264 --noise 6 -o run.mp4 "
      "--truth run_truth.h5 --size 1280x1024\n"
      "  silotwin render --checkerboard 9x6 --square-mm 12 --mm-per-px 0.45 --roll-deg 1.5 "
      "--k1 -0.03 --board-at 60,60 -o board.png --truth corners.csv\n"
      "The truth holds frame, t_s, h_mm, piston_y_px, base_y_px and Q_per_s of every frame (for a "
      "board: ix, iy, x_px, y_px of every inner corner in the recorded image).");
  return [a]() {
    int w = 0, h = 0;
    if (std::sscanf(a->size.c_str(), "%dx%d", &w, &h) != 2 || w < 32 || h < 32)
      throw InputError(fmt::format("--size {}: expected WxH, at least 32x32", a->size));
    if (!a->checkerboard.empty()) return RenderBoard(*a, {w, h});
    if (a->experiment.empty()) throw InputError("render: --experiment is required for a video");
    if (a->truth.empty()) throw InputError("render: --truth is required for a video");
    const Experiment e = LoadExperiment(a->experiment);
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
