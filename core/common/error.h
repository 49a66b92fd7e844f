#pragma once
// Errors that name what is wrong. A broken file or an invalid option throws InputError with a message
// that names the file (or key) and the problem; a degenerate input to an estimator is a result with
// success = false, never an exception.
#include <stdexcept>
#include <string>

namespace stationreg {

class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Thrown when a job is cancelled through its JobControl.
class Cancelled : public std::runtime_error {
 public:
  Cancelled() : std::runtime_error("cancelled") {}
};

}  // namespace stationreg
