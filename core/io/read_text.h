#pragma once
// Helpers shared by the text readers in core/io (not part of the public interface).
#include <string>
#include <string_view>

namespace stationreg::io_detail {

// The whole file's bytes. Throws InputError naming the file when it is missing or unreadable.
std::string ReadWholeFile(const std::string& path);

// Splits `text` into lines (without '\n' or a trailing '\r'); calls fn(line, line_number) with
// 1-based line numbers and stops early when fn returns false.
template <typename Fn>
void ForEachLine(std::string_view text, Fn fn) {
  size_t pos = 0, line_no = 0;
  while (pos < text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    std::string_view line = text.substr(pos, end - pos);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    ++line_no;
    if (!fn(line, line_no)) return;
    pos = end + 1;
  }
}

// Parses a decimal number (also nan/inf); false when the token is not one.
bool ParseDouble(std::string_view token, double* value);

// Lower-cased file extension including the dot (".ply"), "" when none.
std::string LowerExtension(const std::string& path);

}  // namespace stationreg::io_detail
