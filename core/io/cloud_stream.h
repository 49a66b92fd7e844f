#pragma once
// A cloud file read in chunks of points, for work that must not hold the whole cloud (the view's
// octree build). Chunks come in file order; non-finite points are dropped, so that the k-th point
// handed over is the k-th point of ReadCloudFile's cloud.
#include <functional>
#include <string>

#include "core/station/cloud.h"

namespace stationreg {

// Calls sink(chunk) with at most `chunk_points` points at a time (the chunk's shift is the file's,
// the same for every chunk). Binary PLY with fixed-size vertices streams with memory bounded by the
// chunk; other formats are read whole (ReadCloudFile) and handed over in chunks. Throws InputError
// as ReadCloudFile does.
void ForEachCloudChunk(const std::string& path, size_t chunk_points, const std::function<void(const Cloud&)>& sink);

}  // namespace stationreg
