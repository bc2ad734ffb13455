// `silotwin track`: the piston in a video -> h(t), Q(t) in the shared time-series format.
//
// TrackVideo decodes the video (in its own thread) into a PistonTracker (piston_tracker.hpp:
// the scene from frame 0, each frame registered, the refinement after the last). The per-frame
// work is ~0.2 ms at 1280x1024; what the tracker adds to decoding is mostly the refinement after
// the last frame (its re-registrations on two threads): bench/README.md.
//
// MakeMeasurementRun turns the tracked rows into h(t) and Q(t) and flags what cannot be trusted:
// frames not tracked, of low confidence, with a face hidden (h carried by the other face), and
// physically implausible ones (the piston moving up, or jumping further in one frame than any
// discharge of this apparatus can: ten times its Beverloo descent). TrustProblem says why a run
// as a whole is not a trustworthy track (the CLI then exits 1, the outputs written).
#pragma once

#include <filesystem>
#include <functional>
#include <memory>
#include <string>

#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/vision/flow_rate.hpp"
#include "silotwin/vision/piston_tracker.hpp"
#include "silotwin/vision/video_source.hpp"

namespace silotwin::vision {

// InputError for unreadable sources or a piston that cannot be found in frame 0.
TrackResult TrackVideo(const std::filesystem::path& video, const Experiment& e,
                       const TrackOptions& options = {});

// Opens `video` into `source` and initialises a tracker on its first frame (InputError as
// TrackVideo's); the source is left at the second frame.
std::unique_ptr<PistonTracker> StartTracker(const std::filesystem::path& video, const Experiment& e,
                                            const TrackOptions& options,
                                            std::unique_ptr<VideoSource>& source);

// Every frame of `source` (at most `limit`, 0: all) to `consume`, decoding in a second thread
// when `pipelined`; returns the seconds spent decoding.
double ForEachFrame(VideoSource& source, int limit, bool pipelined,
                    const std::function<void(const Frame&)>& consume);

// The measurement run: frame, t_s, piston_y_px, piston_y_err_px, base_shift_px, h_mm, Q_per_s,
// Q_err_per_s, Q_half_window, quality, confidence, flags; calibration, phases, warnings, the share
// of flagged frames, the edge-fit residual, the rows' scatter while moving and the experiment
// file.
Run MakeMeasurementRun(const TrackResult& tracked, const Experiment& e, const std::string& name,
                       const FlowOptions& flow = {});

// Why the run is not a trustworthy track (empty if it is): under 90 % of its frames tracked,
// over 2 % physically implausible, over 10 % of low confidence, or rows that scatter by more than
// max_row_scatter_px about a smooth motion while the piston moves (moving_row_scatter_px). The
// default is the worst of the bars the tracker claims. The scatter is a floor of the rows' error
// only where the piston's speed changes over seconds: a piston that descends in jerks from
// frame to frame (stick-slip under a load, a small column's grain-scale steps) scatters by itself,
// and its bar has to be raised (`silotwin track --max-row-scatter-px`).
inline constexpr double kTrustedRowScatterPx = 0.1;
std::string TrustProblem(const Run& measurement, double max_row_scatter_px = kTrustedRowScatterPx);

// One line for the log: the share of flagged frames by cause and the edge-fit residual.
std::string FlagSummary(const Run& measurement);

}  // namespace silotwin::vision
