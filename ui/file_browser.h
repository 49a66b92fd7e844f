#pragma once
// A file dialog drawn with ImGui (there is no native dialog in a bare GLFW window): folders first,
// then files with one of the wanted extensions; a name field when saving.
#include <functional>
#include <string>
#include <vector>

namespace stationreg::ui {

struct DirEntry {
  std::string name;
  bool is_dir = false;
};

// The entries of `dir` to show: sub-folders (not hidden) then files whose name ends with one of
// `extensions` (all files when empty), each group sorted by name. Unreadable folders give none.
std::vector<DirEntry> ListFolder(const std::string& dir, const std::vector<std::string>& extensions);

class FileBrowser {
 public:
  enum class Mode { kOpen, kSave };
  void Open(const std::string& title, Mode mode, const std::vector<std::string>& extensions,
            const std::string& start_dir, std::function<void(const std::string&)> on_choose,
            const std::string& default_name = "");
  // Draws the dialog when open; calls on_choose with the chosen path.
  void Draw();
  bool is_open() const { return open_; }

 private:
  void Refresh();
  bool open_ = false, just_opened_ = false;
  std::string title_;
  Mode mode_ = Mode::kOpen;
  std::vector<std::string> extensions_;
  std::string dir_;
  char name_[512] = {0};
  std::vector<DirEntry> entries_;
  std::function<void(const std::string&)> on_choose_;
};

}  // namespace stationreg::ui
