#pragma once
// Where the application's own files are: default settings, icons, fonts and the bundled sample project.
// Everything is found from the running executable's location (/proc/self/exe), never from a path fixed at
// build time, so an installed or unpacked copy runs from any prefix and any working directory:
//   installed or unpacked:  <prefix>/bin/stationreg  ->  <prefix>/share/stationreg/
//   build tree:             <build>/stationreg       ->  the folder named in <build>/stationreg-build-tree.txt
//                                                        (written by CMake; the build's sample is <build>/sample/)
// Programs built into sub-folders of the build (tests, benchmarks) find the same marker one or two levels up.
#include <string>

namespace stationreg {

// Absolute path of the running executable.
std::string ExecutablePath();

// The resource folder (holds settings.json, icons/, fonts/), or "" when neither an installed layout nor a build
// tree marker is found beside the executable.
std::string ResourceDir();

// Absolute path of `relative` inside the resource folder. Throws InputError naming the file and the folders
// searched when the resource folder or the file is missing.
std::string ResourceFile(const std::string& relative);

// The bundled sample project: <prefix>/share/stationreg/sample/site.stationreg.json when installed,
// <build>/sample/site.stationreg.json in a build tree; "" when there is none.
std::string SampleProjectPath();

// A TrueType font for the interface: resources/fonts/<file_name> when present, else Debian's copy from
// fonts-dejavu-core (/usr/share/fonts/truetype/dejavu/); "" when neither exists (the caller then uses its
// built-in font).
std::string FontPath(const std::string& file_name = "DejaVuSans.ttf");

// The name of the marker file CMake writes next to the build's executable.
constexpr const char* kBuildTreeMarker = "stationreg-build-tree.txt";

}  // namespace stationreg
