// The Debian package and the tarball, built from this build folder with cpack, unpacked without root into a
// scratch folder and run from there: declared dependencies, installed files, --version, resource lookup from
// the executable's own location, and a headless registration of the installed sample project.
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "tests/test_support.h"

#ifndef STATIONREG_CPACK
#error "STATIONREG_CPACK is defined by packaging/CMakeLists.txt"
#endif

namespace {

namespace fs = std::filesystem;

std::string Quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += (c == '\'') ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// Runs a shell command; returns its exit code, stdout+stderr in *output.
int Shell(const std::string& cmd, std::string* output = nullptr) {
  FILE* pipe = ::popen((cmd + " 2>&1").c_str(), "r");
  if (!pipe) return -1;
  std::string out;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), pipe)) > 0) out.append(buf.data(), n);
  const int status = ::pclose(pipe);
  if (output) *output = out;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

std::string ReadFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string Trim(const std::string& s) {
  const size_t b = s.find_first_not_of(" \t\r\n");
  const size_t e = s.find_last_not_of(" \t\r\n");
  return b == std::string::npos ? std::string() : s.substr(b, e - b + 1);
}

// Builds one package with cpack from the build folder into `out_dir`; returns the package file.
fs::path BuildPackage(const std::string& generator, const std::string& extension, const fs::path& out_dir) {
  std::string log;
  const int rc = Shell("cd " + Quote(STATIONREG_BUILD_DIR) + " && " + Quote(STATIONREG_CPACK) + " -G " + generator +
                           " -B " + Quote(out_dir.string()),
                       &log);
  EXPECT_EQ(rc, 0) << log;
  for (const auto& e : fs::directory_iterator(out_dir)) {
    const std::string name = e.path().filename().string();
    if (name.size() > extension.size() &&
        name.compare(name.size() - extension.size(), extension.size(), extension) == 0)
      return e.path();
  }
  ADD_FAILURE() << "cpack -G " << generator << " wrote no *" << extension << " into " << out_dir << "\n" << log;
  return {};
}

// Package names in a Depends field: "a (>= 1), b | c" -> {a, b, c}.
std::set<std::string> DependsNames(const std::string& depends) {
  std::set<std::string> names;
  std::string item;
  std::istringstream in(depends);
  while (std::getline(in, item, ',')) {
    std::istringstream alts(item);
    std::string alt;
    while (std::getline(alts, alt, '|')) {
      alt = Trim(alt);
      const size_t end = alt.find_first_of(" (:");
      if (!alt.empty()) names.insert(alt.substr(0, end));
    }
  }
  return names;
}

// The libraries the executable names directly (DT_NEEDED), each with its resolved path and the Debian package
// that owns it. Libraries those pull in are their packages' dependencies, not ours.
std::vector<std::pair<std::string, std::string>> LinkedLibraryPackages(const std::string& binary) {
  std::string out;
  EXPECT_EQ(Shell("readelf -d " + Quote(binary), &out), 0) << out;
  std::vector<std::string> needed;
  std::istringstream elf(out);
  std::string line;
  while (std::getline(elf, line)) {
    const size_t open = line.find("(NEEDED)");
    const size_t lb = line.find('[');
    const size_t rb = line.find(']');
    if (open != std::string::npos && lb != std::string::npos && rb > lb)
      needed.push_back(line.substr(lb + 1, rb - lb - 1));
  }
  EXPECT_EQ(Shell("ldd " + Quote(binary), &out), 0) << out;
  std::map<std::string, std::string> resolved;  // soname -> path
  std::istringstream ldd(out);
  while (std::getline(ldd, line)) {
    const size_t arrow = line.find(" => /");
    if (arrow == std::string::npos) continue;
    resolved[Trim(line.substr(0, arrow))] = line.substr(arrow + 4, line.find(" (", arrow) - arrow - 4);
  }
  // The path as the loader found it and as resolved, each with and without the merged /usr prefix: dpkg knows
  // a file under the name its package shipped.
  std::map<std::string, std::vector<std::string>> candidates;
  std::string query;
  for (const std::string& soname : needed) {
    const std::string path = resolved[soname];
    if (path.empty()) continue;
    std::vector<std::string> c = {path};
    std::error_code ec;
    const fs::path real = fs::canonical(path, ec);
    if (!ec) c.push_back(real.string());
    for (const std::string& p : std::vector<std::string>(c))
      c.push_back(p.rfind("/usr/", 0) == 0 ? p.substr(4) : "/usr" + p);
    for (const std::string& p : c) query += " " + Quote(p);
    candidates[soname] = c;
  }
  std::map<std::string, std::string> owner;  // path -> package
  Shell("dpkg -S" + query, &out);            // exit 1 when some candidate is unknown, which is expected
  std::istringstream dpkg(out);
  while (std::getline(dpkg, line)) {
    const size_t sep = line.find(": /");
    if (sep == std::string::npos) continue;
    const std::string pkgs = line.substr(0, sep);
    owner[line.substr(sep + 2)] = Trim(pkgs.substr(0, pkgs.find_first_of(":,")));  // "libfoo1:amd64" -> libfoo1
  }
  std::vector<std::pair<std::string, std::string>> libs;
  for (const std::string& soname : needed) {
    std::string pkg;
    for (const std::string& p : candidates[soname]) {
      if (owner.count(p)) {
        pkg = owner[p];
        break;
      }
    }
    libs.emplace_back(soname + " (" + resolved[soname] + ")", pkg);
  }
  return libs;
}

std::string ListTree(const fs::path& dir) {
  std::string listing;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    listing += fs::relative(e.path(), dir).string() + " " +
               (e.is_regular_file() ? std::to_string(e.file_size()) : std::string("dir")) + "\n";
  }
  return listing;
}

// Width and height from a PNG's IHDR chunk.
std::pair<int, int> PngSize(const fs::path& png) {
  const std::string b = ReadFile(png);
  if (b.size() < 24 || b.compare(1, 3, "PNG") != 0) return {0, 0};
  auto be32 = [&](size_t o) {
    return (int(uint8_t(b[o])) << 24) | (int(uint8_t(b[o + 1])) << 16) | (int(uint8_t(b[o + 2])) << 8) |
           int(uint8_t(b[o + 3]));
  };
  return {be32(16), be32(20)};
}

// What a registration decided, without timings: station status and pose, pair status and transform.
std::string RegistrationSummary(const nlohmann::json& r) {
  std::ostringstream s;
  s.precision(9);
  auto matrix = [&](const nlohmann::json& m) {
    for (const auto& v : m) s << " " << v.get<double>();
  };
  for (const auto& [id, st] : r.at("stations").items()) {
    s << "station " << id << " " << st.at("status").get<std::string>();
    if (st.contains("world_from_station")) matrix(st.at("world_from_station"));
    s << "\n";
  }
  for (const auto& pair : r.at("pairs")) {
    s << "pair " << pair.at("target").get<std::string>() << " " << pair.at("source").get<std::string>() << " "
      << pair.at("status").get<std::string>();
    if (pair.contains("target_from_source")) matrix(pair.at("target_from_source"));
    s << "\n";
  }
  return s.str();
}

// Registers the build tree's own sample with the build's executable: the answer an installed copy must give.
// Without the preparation cache: the build tree's cache may hold what an earlier build of the same version
// computed, and the installed copy starts with none.
std::string BuildTreeRegistration(const fs::path& scratch) {
  const fs::path sample = fs::path(STATIONREG_BUILD_DIR) / "sample" / "site.stationreg.json";
  const fs::path result = scratch / "build-tree-result.json";
  std::string out;
  const int rc = Shell(
      Quote(STATIONREG_BINARY) + " register " + Quote(sample.string()) + " --no-cache --json " + Quote(result.string()),
      &out);
  EXPECT_TRUE(rc == 0 || rc == 3) << "exit " << rc << "\n" << out;
  if (!fs::is_regular_file(result)) return {};
  return RegistrationSummary(nlohmann::json::parse(ReadFile(result)));
}

// Checks an unpacked installation tree `prefix` (the .deb's usr/ or the tarball's top folder) by running its
// executable from `workdir`, a folder outside it.
void CheckInstalledTree(const fs::path& prefix, const fs::path& workdir, bool run_registration,
                        const std::string& reference_result = "") {
  SCOPED_TRACE("installed tree " + prefix.string());
  const fs::path exe = prefix / "bin" / "stationreg";
  const fs::path share = prefix / "share" / "stationreg";
  const fs::path sample = share / "sample" / "site.stationreg.json";
  ASSERT_TRUE(fs::is_regular_file(exe));
  EXPECT_NE(fs::status(exe).permissions() & fs::perms::owner_exec, fs::perms::none);

  // Resources, licence.
  ASSERT_TRUE(fs::is_regular_file(share / "settings.json"));
  const auto settings = nlohmann::json::parse(ReadFile(share / "settings.json"));
  EXPECT_EQ(settings.at("format"), "stationreg-settings");
  EXPECT_TRUE(fs::is_regular_file(share / "icons" / "stationreg.svg"));
  EXPECT_EQ(PngSize(share / "icons" / "stationreg-256.png"), std::make_pair(256, 256));
  ASSERT_TRUE(fs::is_regular_file(sample)) << "the sample project is not in the package";
  const auto project = nlohmann::json::parse(ReadFile(sample));
  EXPECT_EQ(project.at("format"), "stationreg-project");
  const std::string copyright = ReadFile(prefix / "share" / "doc" / "stationreg" / "copyright");
  EXPECT_NE(copyright.find("License: MIT"), std::string::npos);
  EXPECT_NE(copyright.find("Permission is hereby granted"), std::string::npos);

  // The man page and the bash completion, generated from the command line's own help.
  const fs::path man = prefix / "share" / "man" / "man1" / "stationreg.1.gz";
  EXPECT_TRUE(fs::is_regular_file(man)) << "no man page in the package";
  std::string man_text;
  EXPECT_EQ(Shell("gzip -dc " + Quote(man.string()), &man_text), 0);
  EXPECT_EQ(man_text.rfind(".TH STATIONREG 1", 0), 0u) << man_text.substr(0, 200);
  EXPECT_NE(man_text.find(".SS register"), std::string::npos);
  EXPECT_NE(man_text.find("\\-\\-matches\\-csv"), std::string::npos);
  const std::string completion = ReadFile(prefix / "share" / "bash-completion" / "completions" / "stationreg");
  EXPECT_NE(completion.find("complete -o filenames -F _stationreg stationreg"), std::string::npos) << completion;
  EXPECT_NE(completion.find("--matches-csv"), std::string::npos);

  // Desktop integration, present exactly when the build has the window.
  const fs::path desktop = prefix / "share" / "applications" / "stationreg.desktop";
  const fs::path mime = prefix / "share" / "mime" / "packages" / "stationreg.xml";
  if (STATIONREG_PACKAGE_HAS_UI) {
    const std::string entry = ReadFile(desktop);
    EXPECT_NE(entry.find("\nExec=stationreg gui %f\n"), std::string::npos) << entry;
    EXPECT_NE(entry.find("\nMimeType=application/x-stationreg-project;\n"), std::string::npos) << entry;
    EXPECT_NE(entry.find("\nIcon=stationreg\n"), std::string::npos) << entry;
    const std::string types = ReadFile(mime);
    EXPECT_NE(types.find("type=\"application/x-stationreg-project\""), std::string::npos) << types;
    EXPECT_NE(types.find("pattern=\"*.stationreg.json\""), std::string::npos) << types;
    EXPECT_TRUE(fs::is_regular_file(prefix / "share/icons/hicolor/scalable/apps/stationreg.svg"));
    EXPECT_EQ(PngSize(prefix / "share/icons/hicolor/256x256/apps/stationreg.png"), std::make_pair(256, 256));
  } else {
    EXPECT_FALSE(fs::exists(desktop)) << "a build without the window installs no desktop entry";
    EXPECT_FALSE(fs::exists(mime));
  }

  // Nothing of this build folder is baked into the installed program.
  EXPECT_EQ(ReadFile(exe).find(STATIONREG_BUILD_DIR), std::string::npos)
      << "the installed executable contains the build folder path " << STATIONREG_BUILD_DIR;

  const std::string in_workdir = "cd " + Quote(workdir.string()) + " && " + Quote(exe.string());
  std::string out;
  ASSERT_EQ(Shell(in_workdir + " --version", &out), 0) << out;
  EXPECT_EQ(out, std::string("stationreg ") + STATIONREG_VERSION + "\n");

  // The program finds its own resources and sample beside itself, not in the build or source tree.
  ASSERT_EQ(Shell(in_workdir + " resources", &out), 0) << out;
  const fs::path real_share = fs::canonical(share);
  EXPECT_NE(out.find("\nresources: " + real_share.string() + "\n"), std::string::npos) << out;
  EXPECT_NE(out.find("\nsample: " + (real_share / "sample" / "site.stationreg.json").string() + "\n"),
            std::string::npos)
      << out;

  if (!run_registration) return;
  const std::string sample_before = ListTree(share / "sample");
  const fs::path result = workdir / "result.json";
  const int rc = Shell(in_workdir + " register " + Quote(sample.string()) + " --json " + Quote(result.string()), &out);
  // 0: every pair registered, 3: some pair failed with a reason. Either way the installed program read the whole
  // installed project; whether the sample registers is the pipeline's own test.
  ASSERT_TRUE(rc == 0 || rc == 3) << "exit " << rc << "\n" << out;
  const auto r = nlohmann::json::parse(ReadFile(result));
  EXPECT_EQ(r.at("format"), "stationreg-result");
  EXPECT_EQ(r.at("stations").size(), project.at("stations").size());
  EXPECT_FALSE(r.at("pairs").empty());
  EXPECT_EQ(ListTree(share / "sample"), sample_before) << "registration wrote into the installed sample folder";
  // The installed program gives the build's answer on the same project.
  if (!reference_result.empty()) EXPECT_EQ(RegistrationSummary(r), reference_result);
}

TEST(Package, DebDeclaresLinkedLibrariesInstallsAndRunsFromScratchRoot) {
  const fs::path scratch = stationreg::test::ScratchDir("deb");
  const fs::path deb = BuildPackage("DEB", ".deb", scratch / "out");
  ASSERT_FALSE(deb.empty());
  EXPECT_EQ(deb.filename().string().rfind("stationreg_" + std::string(STATIONREG_VERSION) + "-", 0), 0u) << deb;

  std::string field;
  ASSERT_EQ(Shell("dpkg-deb -f " + Quote(deb.string()) + " Package", &field), 0) << field;
  EXPECT_EQ(Trim(field), "stationreg");
  ASSERT_EQ(Shell("dpkg-deb -f " + Quote(deb.string()) + " Version", &field), 0) << field;
  EXPECT_EQ(Trim(field).rfind(STATIONREG_VERSION, 0), 0u) << field;
  std::string arch;
  ASSERT_EQ(Shell("dpkg --print-architecture", &arch), 0);
  ASSERT_EQ(Shell("dpkg-deb -f " + Quote(deb.string()) + " Architecture", &field), 0) << field;
  EXPECT_EQ(Trim(field), Trim(arch));

  // Depends names the Debian package of every library the executable links, and the interface font.
  ASSERT_EQ(Shell("dpkg-deb -f " + Quote(deb.string()) + " Depends", &field), 0) << field;
  const std::set<std::string> depends = DependsNames(field);
  EXPECT_TRUE(depends.count("fonts-dejavu-core")) << field;
  const auto libs = LinkedLibraryPackages(STATIONREG_BINARY);
  ASSERT_FALSE(libs.empty());
  for (const auto& [lib, pkg] : libs) {
    ASSERT_FALSE(pkg.empty()) << lib << " belongs to no Debian package";
    EXPECT_TRUE(depends.count(pkg)) << lib << " comes from " << pkg << ", which Depends does not name: " << field;
  }
  EXPECT_TRUE(depends.count("libc6")) << field;
  if (STATIONREG_PACKAGE_HAS_UI) {
    EXPECT_TRUE(depends.count("libvtk9.1")) << field;
    EXPECT_TRUE(depends.count("libglfw3")) << field;
  }

  const fs::path root = scratch / "root";
  std::string out;
  ASSERT_EQ(Shell("dpkg-deb -x " + Quote(deb.string()) + " " + Quote(root.string()), &out), 0) << out;
  const fs::path workdir = scratch / "elsewhere";
  fs::create_directories(workdir);
  const std::string reference = BuildTreeRegistration(scratch);
  ASSERT_FALSE(reference.empty()) << "the build's own registration of its sample wrote no result";
  CheckInstalledTree(root / "usr", workdir, /*run_registration=*/true, reference);
#if STATIONREG_PACKAGE_HAS_UI
  {
    // The installed window opens the installed sample: VTK, GLFW and GL come from the declared packages.
    // Under the caller's X display, or a private Xvfb as on CI.
    const fs::path png = workdir / "window.png";
    const fs::path script = workdir / "window.txt";
    std::ofstream(script) << "frames 2\nscreenshot " << png.string() << "\nquit\n";
    const char* display = std::getenv("DISPLAY");
    const std::string x = (display && *display) ? "" : "xvfb-run -a -s '-screen 0 1280x800x24' ";
    const fs::path exe = root / "usr" / "bin" / "stationreg";
    const fs::path sample = root / "usr" / "share" / "stationreg" / "sample" / "site.stationreg.json";
    ASSERT_EQ(Shell("cd " + Quote(workdir.string()) + " && " + x + Quote(exe.string()) + " gui " +
                        Quote(sample.string()) + " --script " + Quote(script.string()) + " --width 800 --height 600",
                    &out),
              0)
        << out;
    EXPECT_EQ(PngSize(png), std::make_pair(800, 600)) << out;
  }
#endif
  if (!::testing::Test::HasFailure()) fs::remove_all(scratch);  // kept for a look when something failed
}

TEST(Package, TarballRunsFromAnyFolderItIsUnpackedAndMovedTo) {
  const fs::path scratch = stationreg::test::ScratchDir("tgz");
  const fs::path tgz = BuildPackage("TGZ", ".tar.gz", scratch / "out");
  ASSERT_FALSE(tgz.empty());
  const fs::path unpacked = scratch / "unpacked";
  fs::create_directories(unpacked);
  std::string out;
  ASSERT_EQ(Shell("tar -xzf " + Quote(tgz.string()) + " -C " + Quote(unpacked.string()), &out), 0) << out;
  const fs::path top = unpacked / ("stationreg-" + std::string(STATIONREG_VERSION) + "-Linux");
  ASSERT_TRUE(fs::is_directory(top)) << ListTree(unpacked);
  // Moved after unpacking, to a folder with a space in its name: nothing may depend on where it was unpacked.
  const fs::path moved = scratch / "moved here" / "stationreg";
  fs::create_directories(moved.parent_path());
  fs::rename(top, moved);
  const fs::path workdir = scratch / "elsewhere";
  fs::create_directories(workdir);
  CheckInstalledTree(moved, workdir, /*run_registration=*/true);
  if (!::testing::Test::HasFailure()) fs::remove_all(scratch);
}

}  // namespace
