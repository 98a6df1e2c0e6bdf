#pragma once
// Parts of hilbench built as modules loaded on demand (dlopen), so that a command that does not use
// them loads none of their libraries: the plots (VTK, 44 libraries) and the station view
// (cpp-httplib with OpenSSL, zlib and brotli).
#include <string>

namespace hilbench::app {

/// Loads the module `file_name` from beside the executable (build/bin), or from the path in the
/// environment variable `env_var` when it is set; throws naming `what` and the loader's reason.
/// Loaded once per process and never closed.
void* load_module(const std::string& file_name, const char* env_var, const std::string& what);

/// An entry point of a loaded module; throws when it has none of that name.
void* module_entry(void* module, const char* name, const std::string& what);

template <class Fn>
Fn* module_function(void* module, const char* name, const std::string& what) {
  return reinterpret_cast<Fn*>(module_entry(module, name, what));
}

}  // namespace hilbench::app
