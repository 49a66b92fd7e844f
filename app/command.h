#pragma once
// Sub-commands of the `stationreg` executable. Each command lives in its own app/cmd_*.cpp and
// registers itself with a static CommandRegistrar.
#include <map>
#include <string>
#include <vector>

namespace stationreg::app {

// Exit codes (formats.md): 0 success, 2 bad input, 3 some pair failed.
constexpr int kExitOk = 0;
constexpr int kExitBadInput = 2;
constexpr int kExitPairFailed = 3;

struct Command {
  std::string name;
  std::string usage;    // one line: "register PROJECT [--json FILE] ..."
  std::string summary;  // one sentence
  int (*run)(const std::vector<std::string>& args);  // args after the command name
};

std::map<std::string, Command>& Commands();

struct CommandRegistrar {
  explicit CommandRegistrar(Command c);
};

// A small option parser: positional arguments and --key value / --flag options. Unknown options and
// missing values throw InputError with a message naming the option.
class Args {
 public:
  // `flags`: options without a value; `options`: options with one value.
  Args(const std::vector<std::string>& args, const std::vector<std::string>& flags,
       const std::vector<std::string>& options);
  const std::vector<std::string>& positional() const { return positional_; }
  bool Flag(const std::string& name) const;
  bool Has(const std::string& name) const;
  std::string Get(const std::string& name, const std::string& fallback = "") const;
  double GetDouble(const std::string& name, double fallback) const;
  long GetInt(const std::string& name, long fallback) const;
  // Throws InputError unless there are between min and max positional arguments.
  void ExpectPositional(size_t min, size_t max, const std::string& usage) const;

 private:
  std::vector<std::string> positional_;
  std::map<std::string, std::string> values_;
  std::map<std::string, bool> flags_;
};

}  // namespace stationreg::app
