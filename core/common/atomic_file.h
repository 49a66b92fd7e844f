#pragma once
// Atomic file writes: write to a temporary file beside the target, flush, then rename over it, so a
// failed write never destroys an earlier file.
#include <functional>
#include <ostream>
#include <string>

namespace stationreg {

// Calls write(stream) on a temporary file in the target's folder, then renames it to `path`.
// Throws InputError naming `path` if the folder is not writable or writing fails; the temporary file
// is removed on failure and the earlier file at `path` stays as it was.
void WriteFileAtomically(const std::string& path, const std::function<void(std::ostream&)>& write);

// Same, for writers that need a file name (e.g. cv::imwrite, third-party writers): write(tmp_path)
// must create tmp_path; it is renamed to `path` on success.
void WriteFileAtomicallyByName(const std::string& path,
                               const std::function<void(const std::string& tmp_path)>& write);

}  // namespace stationreg
