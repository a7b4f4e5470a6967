#include "args.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <sstream>

namespace ironcal::cli {
namespace {

std::size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<std::size_t> prev(b.size() + 1), cur(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) prev[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1)});
    }
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

double to_double(const std::string& key, const std::string& v) {
  char* end = nullptr;
  const double d = std::strtod(v.c_str(), &end);
  if (v.empty() || *end != '\0' || !std::isfinite(d)) {
    throw UsageError("--" + key + " needs a finite number (got '" + v + "')");
  }
  return d;
}

}  // namespace

std::string Args::get(const std::string& k, const std::string& def) const {
  auto it = opt.find(k);
  return it == opt.end() ? def : it->second;
}

bool Args::on(const std::string& k, bool def) const {
  if (!has(k)) return def;
  const std::string v = get(k);
  if (v != "on" && v != "off") throw UsageError("--" + k + " takes on or off (got '" + v + "')");
  return v == "on";
}

double Args::number(const std::string& k) const { return to_double(k, get(k)); }

std::vector<double> Args::numbers(const std::string& k, std::size_t n) const {
  std::vector<double> out;
  std::stringstream ss(get(k));
  std::string item;
  while (std::getline(ss, item, ',')) out.push_back(to_double(k, item));
  if (out.size() != n) throw UsageError("--" + k + " needs " + std::to_string(n) + " comma-separated numbers");
  return out;
}

std::string nearest(const std::string& s, const std::vector<std::string>& known) {
  std::string best;
  std::size_t best_d = 4;
  for (const std::string& k : known) {
    const std::size_t d = k.rfind(s, 0) == 0 && !s.empty() ? 1 : edit_distance(s, k);
    if (d < best_d) {
      best_d = d;
      best = k;
    }
  }
  return best;
}

Args parse_args(const CommandSpec& spec, int argc, char** argv, int first) {
  std::vector<std::string> known;
  for (const OptionSpec& o : spec.options) known.push_back(o.name);
  Args a;
  for (int i = first; i < argc; ++i) {
    const std::string s = argv[i];
    if (s == "--help" || s == "-h") throw HelpRequested{command_help(spec)};
    if (s.rfind("--", 0) == 0) {
      const std::string key = s.substr(2);
      if (std::find(known.begin(), known.end(), key) == known.end()) {
        const std::string near = nearest(key, known);
        throw UsageError("unknown option --" + key + " for " + spec.name +
                         (near.empty() ? "" : " (did you mean --" + near + "?)") + "; ironcal " + spec.name +
                         " --help lists them");
      }
      if (i + 1 >= argc) throw UsageError("option --" + key + " needs a value");
      a.opt[key] = argv[++i];
    } else {
      a.pos.push_back(s);
    }
  }
  return a;
}

std::string command_help(const CommandSpec& spec) {
  std::ostringstream o;
  o << "usage: ironcal " << spec.name << " " << spec.positionals << " [options]\n" << spec.summary << "\n\noptions:\n";
  constexpr std::size_t kColumn = 44;  // longer option forms put their help on the next line
  for (const OptionSpec& opt : spec.options) {
    const std::string left = std::string("--") + opt.name + " " + opt.value;
    o << "  " << left;
    if (left.size() + 2 > kColumn) o << "\n" << std::string(kColumn + 2, ' ');
    else o << std::string(kColumn - left.size(), ' ');
    o << opt.help << "\n";
  }
  o << "  --help" << std::string(kColumn - 6, ' ') << "this help\n";
  return o.str();
}

std::string overview(const std::vector<CommandSpec>& specs) {
  std::ostringstream o;
  o << "usage: ironcal COMMAND ... (ironcal COMMAND --help for its options; ironcal --version)\n\ncommands:\n";
  for (const CommandSpec& s : specs) {
    o << "  " << s.name << " " << s.positionals << "\n      " << s.summary << "\n";
  }
  o << "\nexit codes: 0 done, 1 usage, 2 bad input or an output that cannot be written, 3 result not usable\n";
  return o.str();
}

}  // namespace ironcal::cli
