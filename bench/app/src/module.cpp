#include "hilbench/app/module.hpp"
#include "hilbench/core/error.hpp"

#include <dlfcn.h>

#include <cstdlib>
#include <filesystem>
#include <map>
#include <mutex>
#include <stdexcept>

namespace hilbench::app {

void* load_module(const std::string& file_name, const char* env_var, const std::string& what) {
  static std::mutex mutex;
  static std::map<std::string, void*> loaded;
  const std::lock_guard lock(mutex);
  if (const auto it = loaded.find(file_name); it != loaded.end()) return it->second;
  std::string path;
  if (const char* env = std::getenv(env_var); env && *env) {
    path = env;
  } else {
    // Installed: PREFIX/lib/hilbench/; a build tree: beside the executable.
    std::error_code ec;
    const auto exe = std::filesystem::read_symlink("/proc/self/exe", ec);
    const auto installed = exe.parent_path().parent_path() / "lib" / "hilbench" / file_name;
    path = std::filesystem::exists(installed, ec) ? installed.string()
                                                  : (exe.parent_path() / file_name).string();
  }
  // RTLD_NOW: a symbol the module needs and does not find fails here, with its name. Never closed:
  // the plots leave VTK's threads behind.
  void* handle = ::dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (!handle) throw Error("cannot load " + what + ": " + ::dlerror());
  loaded[file_name] = handle;
  return handle;
}

void* module_entry(void* module, const char* name, const std::string& what) {
  void* fn = ::dlsym(module, name);
  if (!fn) throw Error(what + " module has no " + name);
  return fn;
}

}  // namespace hilbench::app
