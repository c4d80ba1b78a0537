#include "core/atomic_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>

namespace fro {

namespace {
Status write_all(int fd, std::string_view data, const std::string& path) {
  while (!data.empty()) {
    ssize_t n = ::write(fd, data.data(), data.size());
    if (n < 0) {
      if (errno == EINTR) continue;
      return ErrnoError("cannot write", path, errno);
    }
    data.remove_prefix(static_cast<size_t>(n));
  }
  return Status::Ok();
}
}  // namespace

Status write_file_atomic(const std::string& path, std::string_view contents) {
  namespace fs = std::filesystem;
  const fs::path target(path);
  const fs::path folder = target.has_parent_path() ? target.parent_path() : fs::path(".");
  std::string tmp = (folder / ("." + target.filename().string() + ".tmp.XXXXXX")).string();
  int fd = ::mkstemp(tmp.data());
  if (fd < 0) return ErrnoError("cannot create temporary file for", path, errno);
  Status st = write_all(fd, contents, tmp);
  if (st.ok() && ::fchmod(fd, 0644) != 0) st = ErrnoError("cannot chmod", tmp, errno);
  if (st.ok() && ::fsync(fd) != 0) st = ErrnoError("cannot fsync", tmp, errno);
  if (::close(fd) != 0 && st.ok()) st = ErrnoError("cannot close", tmp, errno);
  if (st.ok() && ::rename(tmp.c_str(), path.c_str()) != 0) st = ErrnoError("cannot rename over", path, errno);
  if (!st.ok()) {
    ::unlink(tmp.c_str());
    return st;
  }
  // The rename is durable only once the folder entry is on disk.
  int dfd = ::open(folder.c_str(), O_RDONLY | O_DIRECTORY);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
  return Status::Ok();
}

Status make_folder(const std::string& dir, const std::string& option) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return IoError(option + " '" + dir + "': cannot create the folder: " + ec.message());
  return Status::Ok();
}

Result<std::string> read_file(const std::string& path, size_t max_bytes) {
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    if (errno == ENOENT) return NotFound("no such file '" + path + "'");
    return ErrnoError("cannot open", path, errno);
  }
  struct stat sb {};
  if (::fstat(fd, &sb) != 0) {
    int e = errno;
    ::close(fd);
    return ErrnoError("cannot stat", path, e);
  }
  if (S_ISDIR(sb.st_mode)) {
    ::close(fd);
    return InvalidArgument("'" + path + "' is a folder, not a file");
  }
  if (static_cast<size_t>(sb.st_size) > max_bytes) {
    ::close(fd);
    return ResourceExhausted("'" + path + "' is " + std::to_string(sb.st_size) + " bytes, over the limit of " +
                             std::to_string(max_bytes));
  }
  std::string out;
  out.resize(static_cast<size_t>(sb.st_size));
  size_t got = 0;
  while (got < out.size()) {
    ssize_t n = ::read(fd, out.data() + got, out.size() - got);
    if (n < 0) {
      if (errno == EINTR) continue;
      int e = errno;
      ::close(fd);
      return ErrnoError("cannot read", path, e);
    }
    if (n == 0) break;
    got += static_cast<size_t>(n);
  }
  ::close(fd);
  out.resize(got);
  return out;
}

}  // namespace fro
