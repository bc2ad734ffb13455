#include "silotwin/core/atomic_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <fstream>

#include <fmt/format.h>

#include "silotwin/core/error.hpp"

namespace silotwin {

std::filesystem::path TempPathFor(const std::filesystem::path& path) {
  std::filesystem::path temp = path;
  static std::atomic<unsigned long> calls{0};
  temp += fmt::format(".tmp-{}-{}", static_cast<long>(getpid()), calls++);
  return temp;
}

void CommitTempFile(const std::filesystem::path& temp, const std::filesystem::path& path) {
  const int fd = ::open(temp.c_str(), O_RDONLY);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
  std::error_code ec;
  std::filesystem::rename(temp, path, ec);
  if (ec) {
    std::filesystem::remove(temp, ec);
    throw RunError(fmt::format("{}: cannot move the finished file into place: {}", path.string(),
                               ec.message()));
  }
}

void WriteFileAtomically(const std::filesystem::path& path, const std::string& content) {
  const auto temp = TempPathFor(path);
  {
    std::ofstream out(temp, std::ios::binary | std::ios::trunc);
    if (!out) throw RunError(fmt::format("{}: cannot create file for writing", path.string()));
    out << content;
    out.flush();
    if (!out) {
      std::error_code ec;
      std::filesystem::remove(temp, ec);
      throw RunError(fmt::format("{}: write failed (disk full?)", path.string()));
    }
  }
  CommitTempFile(temp, path);
}

}  // namespace silotwin
