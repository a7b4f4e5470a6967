// Command-line arguments of the `ironcal` command: each command's options
// declared once (name, value, help), from which parsing, `--help` and the
// "did you mean" of a mistyped option all come.
#pragma once

#include <map>
#include <stdexcept>
#include <string>
#include <vector>

namespace ironcal::cli {

// Exit codes, one per kind of outcome (README, "The command").
enum ExitCode : int {
  kExitOk = 0,
  kExitUsage = 1,     // unknown command or option, bad option value
  kExitInput = 2,     // bad input or an output that cannot be written (one line on stderr)
  kExitUnusable = 3,  // ran, but the result is not usable (the prior is reported)
};

struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// `--help` or `-h` was given: print the command's help, exit 0.
struct HelpRequested {
  std::string text;
};

struct OptionSpec {
  const char* name;   // without the leading --
  const char* value;  // what it takes, e.g. "UT", "on|off (default off)"
  const char* help;   // one line; "" for none
};

struct CommandSpec {
  const char* name;         // "calibrate"
  const char* positionals;  // "LOG.csv"
  const char* summary;      // one line
  std::vector<OptionSpec> options;
};

struct Args {
  std::vector<std::string> pos;
  std::map<std::string, std::string> opt;
  std::string get(const std::string& k, const std::string& def = "") const;
  bool has(const std::string& k) const { return opt.count(k) > 0; }
  // "on"/"off" (default def); UsageError otherwise.
  bool on(const std::string& k, bool def) const;
  // A finite number; UsageError otherwise.
  double number(const std::string& k) const;
  // n comma-separated numbers.
  std::vector<double> numbers(const std::string& k, std::size_t n) const;
};

// argv[first..]: --key value pairs and positionals. Throws UsageError for an
// unknown option (naming the nearest known one) or a missing value, and
// HelpRequested for --help / -h.
Args parse_args(const CommandSpec& spec, int argc, char** argv, int first);

// The command's help: usage line, summary, every option with its value and help.
std::string command_help(const CommandSpec& spec);
// The overview: every command's usage line.
std::string overview(const std::vector<CommandSpec>& specs);

// The known name nearest to s (edit distance at most 3, or a prefix), or "".
std::string nearest(const std::string& s, const std::vector<std::string>& known);

}  // namespace ironcal::cli
