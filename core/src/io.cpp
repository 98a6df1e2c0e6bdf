#include "hilbench/core/io.hpp"
#include "hilbench/core/error.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace hilbench::core {

Error io_error(const std::string& path, const std::string& what) {
  const int e = errno;
  return Error(path + ": " + what + (e ? std::string(" (") + std::strerror(e) + ")" : ""));
}

void require_regular_file(const std::string& path) {
  std::error_code ec;
  const auto st = std::filesystem::status(path, ec);
  if (!ec && std::filesystem::exists(st) && !std::filesystem::is_regular_file(st))
    throw Error(path + ": not a regular file");
}

std::string read_file(const std::string& path) {
  require_regular_file(path);
  errno = 0;
  std::ifstream in(path, std::ios::binary);
  if (!in) throw io_error(path, "cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw io_error(path, "read failed");
  return ss.str();
}

namespace {
// A full disk's one room is the old file's own: the new one is written over it in place when it
// fits in the space the old one already holds (no block to allocate), else nothing is touched.
// Not safe against a kill mid-write as the rename is, but only taken when the rename cannot be.
bool rewrite_in_place(const std::string& path, const std::string& bytes) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode) ||
      static_cast<uint64_t>(st.st_blocks) * 512 < bytes.size())
    return false;
  const int fd = ::open(path.c_str(), O_WRONLY | O_CLOEXEC);
  if (fd < 0) return false;
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t w =
        ::pwrite(fd, bytes.data() + done, bytes.size() - done, static_cast<off_t>(done));
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) break;
    done += static_cast<size_t>(w);
  }
  const bool ok = done == bytes.size() && ::ftruncate(fd, static_cast<off_t>(bytes.size())) == 0;
  ::close(fd);
  return ok;
}
}  // namespace

void write_file(const std::string& path, const std::string& bytes, bool durable) {
  const std::filesystem::path p(path);
  std::string name = p.filename().string();
  name.insert(0, 1, '.');
  name += ".tmp";
  const std::filesystem::path tmp = p.parent_path() / name;
  std::error_code ec;
  // The new file whole (and on the disk, when durable), or an errno to say why not.
  auto write_tmp = [&]() -> int {
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) return errno;
    size_t done = 0;
    while (done < bytes.size()) {
      const ssize_t w = ::write(fd, bytes.data() + done, bytes.size() - done);
      if (w < 0 && errno == EINTR) continue;
      if (w <= 0) break;
      done += static_cast<size_t>(w);
    }
    int err = done == bytes.size() ? 0 : (errno ? errno : EIO);
    if (!err && durable && ::fsync(fd) != 0) err = errno;
    if (::close(fd) != 0 && !err) err = errno;
    return err;
  };
  errno = 0;
  if (const int err = write_tmp()) {
    std::filesystem::remove(tmp, ec);
    if (!durable && (err == ENOSPC || err == EDQUOT) && rewrite_in_place(path, bytes)) return;
    errno = err;
    throw io_error(path, "write failed");
  }
  std::filesystem::rename(tmp, p, ec);
  if (ec) {
    const std::string why = ec.message();
    std::filesystem::remove(tmp, ec);
    throw Error(path + ": write failed (" + why + ")");
  }
  if (durable) {  // the rename itself made durable: the folder synced too
    const std::string dir = p.has_parent_path() ? p.parent_path().string() : ".";
    const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd >= 0) {
      ::fsync(dfd);
      ::close(dfd);
    }
  }
}

std::string utc_now() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char b[32];
  std::strftime(b, sizeof b, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return b;
}

}  // namespace hilbench::core
