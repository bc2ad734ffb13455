// The silotwin subcommands. Each Setup* declares its options and help on `cmd` and returns the
// function that runs it once the command line is parsed; that function returns the exit status.
#pragma once

#include <functional>

#include <CLI/CLI.hpp>

namespace silotwin::cli {

using CommandRunner = std::function<int()>;

CommandRunner SetupCheck(CLI::App& cmd);
CommandRunner SetupCalibrate(CLI::App& cmd);
CommandRunner SetupFit(CLI::App& cmd);
CommandRunner SetupSimulate(CLI::App& cmd);
CommandRunner SetupSweep(CLI::App& cmd);
CommandRunner SetupReport(CLI::App& cmd);
CommandRunner SetupTrack(CLI::App& cmd);
CommandRunner SetupRender(CLI::App& cmd);
CommandRunner SetupCalibrateCamera(CLI::App& cmd);

}  // namespace silotwin::cli
