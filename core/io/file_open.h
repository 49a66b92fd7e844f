#pragma once
// Opening a file for reading, shared by the binary readers in core/io (not part of the public interface).
#include <cstdint>
#include <string>

namespace stationreg::io_detail {

// Opens `path` read-only (close-on-exec) and returns its descriptor, its length in *size. Throws InputError
// naming the file when it does not exist, cannot be opened, or is not a regular file (a folder, a device).
int OpenRegularFile(const std::string& path, uint64_t* size);

}  // namespace stationreg::io_detail
