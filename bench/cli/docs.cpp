// The man page and the bash completion, both written from the parser's own tree at build time
// (hilbench --man, hilbench --bash-completion): they list exactly the commands and options there
// are.
#include <string>
#include <vector>

#include "command.hpp"
#include "hilbench/version.hpp"

namespace hilbench::cli {

namespace {

// Text for roff: a backslash is \e, a line starting with . or ' is protected with \&.
std::string roff(const std::string& text) {
  std::string out;
  bool line_start = true;
  for (const char c : text) {
    if (line_start && (c == '.' || c == '\'')) out += "\\&";
    if (c == '\\')
      out += "\\e";
    else if (c == '-')
      out += "\\-";
    else
      out += c;
    line_start = c == '\n';
  }
  return out;
}

void each_command(const CLI::App& app, const std::string& path,
                  const std::function<void(const CLI::App&, const std::string&)>& fn) {
  for (const CLI::App* sub : app.get_subcommands({})) {
    const std::string p = path.empty() ? sub->get_name() : path + " " + sub->get_name();
    fn(*sub, p);
    each_command(*sub, p, fn);
  }
}

std::string words(const std::vector<std::string>& w) {
  std::string s;
  for (const auto& x : w) s += (s.empty() ? "" : " ") + x;
  return s;
}

std::vector<std::string> sub_names(const CLI::App& app) {
  std::vector<std::string> n;
  for (const CLI::App* sub : app.get_subcommands({})) n.push_back(sub->get_name());
  return n;
}

std::vector<std::string> option_names(const CLI::App& app) {
  std::vector<std::string> n;
  for (const CLI::Option* o : app.get_options()) {
    for (const auto& l : o->get_lnames()) n.push_back("--" + l);
    for (const auto& s : o->get_snames()) n.push_back("-" + s);
  }
  return n;
}

}  // namespace

std::string man_page(const CLI::App& app) {
  std::string m = ".TH HILBENCH 1 \"\" \"hilbench " + std::string(kCodeVersion) +
                  "\" \"User Commands\"\n"
                  ".SH NAME\nhilbench \\- hardware-in-the-loop bench for magnetometer/GNSS "
                  "attitude measurement\n"
                  ".SH SYNOPSIS\n.B hilbench\n\\fICOMMAND\\fR [\\fIOPTIONS\\fR...]\n"
                  ".SH DESCRIPTION\n"
                  "hilbench drives a 3-axis turntable (Modbus TCP or RTU, or CANopen CiA 402 over "
                  "SocketCAN) through a profile while it logs HMR2300R magnetometers and a BN-250 "
                  "GNSS receiver; then it calibrates the magnetometers (least-squares ellipsoid "
                  "fit), runs the attitude filter against the table's truth and gives a verdict "
                  "with a report and a record. With \\fB--sim\\fR the same code runs against "
                  "simulated devices that speak the same wire protocols.\n"
                  ".SH COMMANDS\n";
  each_command(app, "", [&](const CLI::App& sub, const std::string& path) {
    m += ".SS \"hilbench " + path + "\"\n.nf\n" + roff(sub.help()) + ".fi\n";
  });
  m += ".SH EXIT STATUS\n"
       "0: done (run, demo, analyze: PASS or MARGINAL; calibrate: every gate passed; doctor: "
       "ready; sync: every record sent; validate: valid), and for \\-\\-help and \\-\\-version. "
       "1: a verdict against (FAIL, a gate failed, not ready, a record refused, a problem "
       "found). 2: ERROR, ABORTED or INTERRUPTED, a usage error, or any other failure. 129, "
       "130, 143: manual turntable motion ended by SIGHUP, SIGINT, SIGTERM.\n"
       ".SH ENVIRONMENT\n"
       ".TP\n.B HILBENCH_FIXTURES\nprofiles, simulator configs, station and table examples "
       "(default: PREFIX/share/hilbench)\n"
       ".TP\n.B HILBENCH_MAGNETIC\nthe WMM2025 model in GeographicLib's format (default: "
       "PREFIX/share/hilbench/magnetic)\n"
       ".TP\n.B HILBENCH_WEB\nthe station view's page (default: PREFIX/share/hilbench/web)\n"
       ".TP\n.B HILBENCH_OUTBOX\nrecords waiting for their database (default: "
       "$XDG_DATA_HOME/hilbench/outbox)\n"
       ".TP\n.B HILBENCH_LOCK_DIR\nthe bench locks (default: /run/lock/hilbench)\n"
       ".TP\n.B XDG_DATA_HOME\nthe default results databases hilbench.db and simulated.db "
       "(default: ~/.local/share)\n"
       ".SH FILES\n"
       ".TP\n.I /etc/hilbench/station.yaml\nthe station file of the hilbench-station service\n"
       ".TP\n.I PREFIX/share/doc/hilbench/\nthe README and the documents it cites\n"
       ".SH SEE ALSO\n"
       "README.md and docs/ in PREFIX/share/doc/hilbench; docs/rules.md lists every safety and "
       "record rule with the test that proves it.\n";
  return m;
}

std::string bash_completion(const CLI::App& app) {
  std::string subs = "  case \"$1\" in\n    \"\") echo \"" + words(sub_names(app)) + "\" ;;\n";
  std::string opts = "  case \"$1\" in\n    \"\") echo \"" + words(option_names(app)) + "\" ;;\n";
  each_command(app, "", [&](const CLI::App& sub, const std::string& path) {
    if (const auto n = sub_names(sub); !n.empty())
      subs += "    \"" + path + "\") echo \"" + words(n) + "\" ;;\n";
    opts += "    \"" + path + "\") echo \"" + words(option_names(sub)) + "\" ;;\n";
  });
  return "# bash completion for hilbench " + std::string(kCodeVersion) +
         " (written by hilbench --bash-completion)\n"
         "_hilbench_subs() {\n" +
         subs + "  esac\n}\n_hilbench_opts() {\n" + opts +
         "  esac\n}\n"
         "_hilbench() {\n"
         "  local cur=\"${COMP_WORDS[COMP_CWORD]}\" path=\"\" w i\n"
         "  for ((i = 1; i < COMP_CWORD; i++)); do\n"
         "    w=\"${COMP_WORDS[i]}\"\n"
         "    [[ $w == -* ]] && continue\n"
         "    [[ \" $(_hilbench_subs \"$path\") \" == *\" $w \"* ]] && path=\"${path:+$path "
         "}$w\"\n"
         "  done\n"
         "  if [[ $cur == -* ]]; then\n"
         "    mapfile -t COMPREPLY < <(compgen -W \"$(_hilbench_opts \"$path\")\" -- \"$cur\")\n"
         "  else\n"
         "    mapfile -t COMPREPLY < <(compgen -W \"$(_hilbench_subs \"$path\")\" -- \"$cur\")\n"
         "    ((${#COMPREPLY[@]})) || mapfile -t COMPREPLY < <(compgen -f -- \"$cur\")\n"
         "  fi\n"
         "}\n"
         "complete -o filenames -F _hilbench hilbench\n";
}

}  // namespace hilbench::cli
