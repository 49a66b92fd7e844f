#include "app/command.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>

#include "core/common/error.h"

namespace stationreg::app {

std::map<std::string, Command>& Commands() {
  static std::map<std::string, Command> commands;
  return commands;
}

CommandRegistrar::CommandRegistrar(Command c) { Commands()[c.name] = std::move(c); }

Args::Args(const std::vector<std::string>& args, const std::vector<std::string>& flags,
           const std::vector<std::string>& options) {
  auto is = [](const std::vector<std::string>& v, const std::string& s) {
    return std::find(v.begin(), v.end(), s) != v.end();
  };
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a.size() > 2 && a.rfind("--", 0) == 0) {
      std::string key = a.substr(2), value;
      const size_t eq = key.find('=');
      bool has_inline = eq != std::string::npos;
      if (has_inline) {
        value = key.substr(eq + 1);
        key = key.substr(0, eq);
      }
      if (is(flags, key)) {
        if (has_inline) throw InputError("option --" + key + " takes no value");
        flags_[key] = true;
      } else if (is(options, key)) {
        if (!has_inline) {
          if (i + 1 >= args.size()) throw InputError("option --" + key + " needs a value");
          value = args[++i];
        }
        values_[key] = value;
      } else {
        throw InputError("unknown option --" + key);
      }
    } else {
      positional_.push_back(a);
    }
  }
}

bool Args::Flag(const std::string& name) const { return flags_.count(name) > 0; }
bool Args::Has(const std::string& name) const { return values_.count(name) > 0; }

std::string Args::Get(const std::string& name, const std::string& fallback) const {
  auto it = values_.find(name);
  return it == values_.end() ? fallback : it->second;
}

double Args::GetDouble(const std::string& name, double fallback) const {
  auto it = values_.find(name);
  if (it == values_.end()) return fallback;
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(it->second.c_str(), &end);
  if (end == it->second.c_str() || *end != '\0' || errno != 0 || !std::isfinite(v)) {
    throw InputError("option --" + name + ": '" + it->second + "' is not a number");
  }
  return v;
}

long Args::GetInt(const std::string& name, long fallback) const {
  auto it = values_.find(name);
  if (it == values_.end()) return fallback;
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(it->second.c_str(), &end, 10);
  if (end == it->second.c_str() || *end != '\0' || errno != 0) {
    throw InputError("option --" + name + ": '" + it->second + "' is not a whole number");
  }
  return v;
}

void Args::ExpectPositional(size_t min, size_t max, const std::string& usage) const {
  if (positional_.size() < min || positional_.size() > max) {
    throw InputError("usage: stationreg " + usage);
  }
}

}  // namespace stationreg::app
