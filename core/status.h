// The project's one error convention (docs/ERRORS.md): fallible functions return Status or Result<T>;
// runtime outcomes are data, never exceptions. Exceptions from third-party code (nlohmann::json,
// OpenCV, CLI11) are caught at the boundary that calls it and turned into a Status there.
#pragma once

#include <cassert>
#include <string>
#include <string_view>
#include <utility>
#include <variant>

namespace fro {

enum class ErrorCode {
  kOk = 0,
  kInvalidArgument,     // the caller passed a value outside the function's domain
  kOutOfRange,          // a value is valid in type but outside a model's domain (e.g. gaze >= 90 deg)
  kNotFound,            // a file, device or key that should exist does not
  kParse,               // input text or bytes could not be parsed (JSON, PNG, protocol frame)
  kIo,                  // the OS refused a read, write, open, ioctl
  kUnsupported,         // a valid request this build or device cannot do
  kResourceExhausted,   // memory, disk, queue: refused before allocation where possible
  kFailedPrecondition,  // the system is not in a state that allows the request
  kTimeout,             // a deadline passed
  kDevice,              // a device answered with a fault
  kDisconnected,        // a device or peer went away
  kCancelled,           // the caller asked to stop
  kProtocol,            // a peer broke the protocol (bad CRC, wrong sequence, bad length)
  kInternal,            // a bug: an invariant of ours broke
};

// Stable snake_case name, used in JSON replies and in messages ("invalid_argument").
std::string_view error_code_name(ErrorCode code);

class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(ErrorCode code, std::string message) : code_(code), message_(std::move(message)) {}

  static Status Ok() { return Status(); }

  bool ok() const { return code_ == ErrorCode::kOk; }
  ErrorCode code() const { return code_; }
  const std::string& message() const { return message_; }

  // "invalid_argument: gaze_deg is NaN"; "ok" for success.
  std::string to_string() const;

  // Prefixes the message with where it happened: "scene.json: planes[0].depth_d: must be >= 0".
  Status with_context(std::string_view where) const;

 private:
  ErrorCode code_ = ErrorCode::kOk;
  std::string message_;
};

// Short constructors, one per code, so call sites read as the error they report.
Status InvalidArgument(std::string message);
Status OutOfRange(std::string message);
Status NotFound(std::string message);
Status ParseError(std::string message);
Status IoError(std::string message);
Status Unsupported(std::string message);
Status ResourceExhausted(std::string message);
Status FailedPrecondition(std::string message);
Status Timeout(std::string message);
Status DeviceError(std::string message);
Status Disconnected(std::string message);
Status Cancelled(std::string message);
Status ProtocolError(std::string message);
Status InternalError(std::string message);

// IoError naming the path and strerror(errno).
Status ErrnoError(std::string_view what, std::string_view path, int errno_value);

// A value or the Status that explains why there is none.
template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : storage_(std::move(value)) {}  // NOLINT: implicit by design, like std::expected
  Result(Status status) : storage_(std::move(status)) {  // NOLINT
    assert(!std::get<Status>(storage_).ok() && "a Result holding a Status must hold an error");
  }

  bool ok() const { return std::holds_alternative<T>(storage_); }
  const Status& status() const {
    static const Status kOkStatus;
    return ok() ? kOkStatus : std::get<Status>(storage_);
  }

  T& value() & { return std::get<T>(storage_); }
  const T& value() const& { return std::get<T>(storage_); }
  T&& value() && { return std::get<T>(std::move(storage_)); }

  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }

  T value_or(T fallback) const { return ok() ? value() : std::move(fallback); }

 private:
  std::variant<T, Status> storage_;
};

}  // namespace fro

#define FRO_CONCAT_INNER(a, b) a##b
#define FRO_CONCAT(a, b) FRO_CONCAT_INNER(a, b)

// Returns the Status from the enclosing function if `expr` failed.
#define FRO_RETURN_IF_ERROR(expr)                  \
  do {                                             \
    ::fro::Status fro_status_ = (expr);            \
    if (!fro_status_.ok()) return fro_status_;     \
  } while (0)

// `lhs` = the value of a Result, or return its Status. `lhs` may declare: FRO_ASSIGN_OR_RETURN(auto x, f());
#define FRO_ASSIGN_OR_RETURN(lhs, expr) FRO_ASSIGN_OR_RETURN_IMPL(FRO_CONCAT(fro_result_, __LINE__), lhs, expr)
#define FRO_ASSIGN_OR_RETURN_IMPL(tmp, lhs, expr) \
  auto tmp = (expr);                              \
  if (!tmp.ok()) return tmp.status();             \
  lhs = std::move(tmp).value()
