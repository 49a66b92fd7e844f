#!/usr/bin/env bash
# Set-up, build, run and test StationReg on Debian 12.
#   bash packaging/setup.sh run    install packages, build, run the sample project (window or headless)
#   bash packaging/setup.sh test   install packages, build, run the whole test suite
#   bash packaging/setup.sh deps   install the Debian packages only
#   bash packaging/setup.sh build  install and build only
#   bash packaging/setup.sh bench  also install the benchmarks' peers (Open3D), then build
#   bash packaging/setup.sh sanitize  the AddressSanitizer + UBSan build (clang) with its core tests and fuzz targets
# `test` runs the normal suite, then the sanitizer build's core tests and each fuzz target for
# STATIONREG_FUZZ_SECONDS (default 20).
# Safe to run again: apt skips what is installed, the build is incremental (ccache when present).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${STATIONREG_BUILD_DIR:-$here/build}"
jobs="$(nproc 2>/dev/null || echo 2)"
sbuild="${STATIONREG_SANITIZE_BUILD_DIR:-$here/build-sanitize}"
fuzz_seconds="${STATIONREG_FUZZ_SECONDS:-20}"
# The core tests run under AddressSanitizer + UBSan (`ctest -L core` in the sanitizer build) except
# STATIONREG_SANITIZE_EXCLUDE (a ctest regular expression; set it empty to run every core test). By default it
# leaves out the whole-site runs, the packaging and the Slurm engine: they run in the normal suite, and their
# code runs sanitized in the smaller tests (ARCHITECTURE.md, "Sanitizer build and fuzzing", with the figures).
# STATIONREG_SANITIZE_TESTS narrows the run to a regular expression (default: all).
sanitize_exclude_default='^(slurm_register|Package\.|ChangedSites\.|JobsTest\.(AutomaticPairs|TheSecondRound|AStationOfAnotherSite|FolderJobs|PlanningAfter)|StationCacheTest\.(AutomaticPairs|AStationIsHeld|AChanged|SecondRun))'
sanitize_exclude="${STATIONREG_SANITIZE_EXCLUDE-$sanitize_exclude_default}"
sanitize_tests="${STATIONREG_SANITIZE_TESTS:-.}"

PACKAGES=(build-essential cmake ninja-build pkg-config ccache git
  libeigen3-dev libopencv-dev libpcl-dev libvtk9-dev libglfw3-dev libimgui-dev
  nlohmann-json3-dev libgtest-dev libgmock-dev libceres-dev
  libpugixml-dev libcli11-dev fonts-dejavu-core
  clang clang-format libfuzzer-14-dev libclang-rt-14-dev
  slurm-wlm munge
  xvfb xauth x11-utils mesa-utils libgl1-mesa-dri
  )
# The peers the benchmarks run side by side (Open3D, run with /usr/bin/python3); not needed to build or test.
BENCH_PACKAGES=(python3-open3d python3-numpy)

deps() {
  local missing=()
  for p in "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if [ ${#missing[@]} -eq 0 ]; then
    echo "setup: all Debian packages present"
    return
  fi
  echo "setup: installing ${missing[*]}"
  local sudo=""
  [ "$(id -u)" -ne 0 ] && sudo="sudo"
  $sudo apt-get update -q
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
}

build() {
  # Paths relative to the checkout in ccache's keys, so that another clone reuses the cache.
  export CCACHE_BASEDIR="$here"
  cmake -S "$here" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release
  cmake --build "$build" -j "$jobs"
  peers
}

peers() {
  # A second E57 reader for the tests (the Rust e57 crate as WebAssembly, from npm); the test that
  # uses it skips without it.
  [ -d "$build/peers/node_modules/web-e57" ] && return
  if command -v npm >/dev/null 2>&1; then
    npm install --silent --no-audit --no-fund --prefix "$build/peers" web-e57@1.2.0 >/dev/null 2>&1 ||
      echo "setup: web-e57 not installed; the E57 second-reader test will skip"
  fi
}

sanitize_build() {
  export CCACHE_BASEDIR="$here"
  local t0=$SECONDS
  CC=clang CXX=clang++ cmake -S "$here" -B "$sbuild" -G Ninja -DCMAKE_BUILD_TYPE=Release -DSTATIONREG_FUZZ=ON \
    -DSTATIONREG_FUZZ_SECONDS="$fuzz_seconds"
  # Everything this configuration has: core, program, every core test, the fuzz targets (no UI, no benchmarks).
  cmake --build "$sbuild" -j "$jobs"
  echo "setup: the sanitizer build took $((SECONDS - t0)) s"
}

sanitize_test() {
  cd "$sbuild"
  local t0=$SECONDS
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    ctest --output-on-failure -j "$jobs" --timeout 900 -L core -R "$sanitize_tests" ${sanitize_exclude:+-E "$sanitize_exclude"}
  echo "setup: sanitized core tests took $((SECONDS - t0)) s"
  t0=$SECONDS
  ctest --output-on-failure -j "$jobs" -L fuzz
  echo "setup: fuzzing took $((SECONDS - t0)) s"
}

with_display() {
  # Runs "$@" with an X display: the caller's, or a private Xvfb started here and stopped after
  # (the command's exit code is returned as it is).
  if [ -n "${DISPLAY:-}" ] && xdpyinfo >/dev/null 2>&1; then
    "$@"
    return
  fi
  local n=91
  while [ -e "/tmp/.X$n-lock" ] || [ -e "/tmp/.X11-unix/X$n" ]; do n=$((n + 1)); done
  Xvfb ":$n" -screen 0 1600x1000x24 -nolisten tcp >"${TMPDIR:-/tmp}/stationreg-xvfb-$n.log" 2>&1 &
  local xvfb=$!
  local i
  for i in $(seq 100); do
    DISPLAY=":$n" xdpyinfo >/dev/null 2>&1 && break
    sleep 0.1
  done
  local rc=0
  DISPLAY=":$n" "$@" || rc=$?
  kill "$xvfb" 2>/dev/null || true
  wait "$xvfb" 2>/dev/null || true
  return $rc
}

run() {
  local sample="$build/sample/site.stationreg.json"
  if [ -n "${DISPLAY:-}" ] && command -v xdpyinfo >/dev/null && xdpyinfo >/dev/null 2>&1; then
    "$build/stationreg" gui "$sample"
  else
    local out="$build/sample-output"
    mkdir -p "$out"
    echo "setup: no display; registering the sample project headless into $out"
    set +e
    "$build/stationreg" register "$sample" --json "$out/result.json" \
      --matches-csv "$out/matches.csv" --out "$out/merged.ply" --report "$out/report.html"
    local rc=$?
    set -e
    echo "setup: wrote $out/result.json, $out/merged.ply, $out/report.html (exit $rc)"
    return $rc
  fi
}

test_all() {
  cd "$build"
  with_display ctest --output-on-failure -j "$jobs" --timeout 900
}

case "${1:-}" in
  deps) deps "${PACKAGES[@]}" ;;
  build) deps "${PACKAGES[@]}"; build ;;
  bench) deps "${PACKAGES[@]}" "${BENCH_PACKAGES[@]}"; build ;;
  run) deps "${PACKAGES[@]}"; build; run ;;
  test) deps "${PACKAGES[@]}"; build; test_all; sanitize_build; sanitize_test ;;
  sanitize) deps "${PACKAGES[@]}"; sanitize_build; sanitize_test ;;
  *) echo "usage: bash packaging/setup.sh run|test|deps|build|bench|sanitize" >&2; exit 2 ;;
esac
