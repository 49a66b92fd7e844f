#include "core/common/atomic_file.h"

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "core/common/error.h"

namespace stationreg {
namespace {

std::string TempNameFor(const std::string& path) {
  std::filesystem::path p(path);
  std::string name = "." + p.filename().string() + ".tmp" + std::to_string(::getpid());
  return (p.parent_path() / name).string();
}

void CommitTemp(const std::string& tmp, const std::string& path) {
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    int err = errno;
    std::remove(tmp.c_str());
    throw InputError(path + ": cannot write file (" + std::strerror(err) + ")");
  }
}

}  // namespace

void WriteFileAtomically(const std::string& path, const std::function<void(std::ostream&)>& write) {
  const std::string tmp = TempNameFor(path);
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) {
      throw InputError(path + ": cannot write file (" + std::strerror(errno) + ")");
    }
    try {
      write(out);
      out.flush();
      if (!out) throw InputError(path + ": write failed (disk full or I/O error)");
    } catch (...) {
      out.close();
      std::remove(tmp.c_str());
      throw;
    }
  }
  CommitTemp(tmp, path);
}

void WriteFileAtomicallyByName(const std::string& path,
                               const std::function<void(const std::string&)>& write) {
  const std::string tmp = TempNameFor(path);
  try {
    write(tmp);
  } catch (...) {
    std::remove(tmp.c_str());
    throw;
  }
  if (!std::filesystem::exists(tmp)) {
    throw InputError(path + ": cannot write file");
  }
  CommitTemp(tmp, path);
}

}  // namespace stationreg
