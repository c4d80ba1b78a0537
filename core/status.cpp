#include "core/status.h"

#include <cstring>

namespace fro {

std::string_view error_code_name(ErrorCode code) {
  switch (code) {
    case ErrorCode::kOk: return "ok";
    case ErrorCode::kInvalidArgument: return "invalid_argument";
    case ErrorCode::kOutOfRange: return "out_of_range";
    case ErrorCode::kNotFound: return "not_found";
    case ErrorCode::kParse: return "parse_error";
    case ErrorCode::kIo: return "io_error";
    case ErrorCode::kUnsupported: return "unsupported";
    case ErrorCode::kResourceExhausted: return "resource_exhausted";
    case ErrorCode::kFailedPrecondition: return "failed_precondition";
    case ErrorCode::kTimeout: return "timeout";
    case ErrorCode::kDevice: return "device_error";
    case ErrorCode::kDisconnected: return "disconnected";
    case ErrorCode::kCancelled: return "cancelled";
    case ErrorCode::kProtocol: return "protocol_error";
    case ErrorCode::kInternal: return "internal";
  }
  return "unknown";
}

std::string Status::to_string() const {
  if (ok()) return "ok";
  std::string out(error_code_name(code_));
  out += ": ";
  out += message_;
  return out;
}

Status Status::with_context(std::string_view where) const {
  if (ok()) return *this;
  std::string message(where);
  message += ": ";
  message += message_;
  return Status(code_, std::move(message));
}

Status InvalidArgument(std::string m) { return {ErrorCode::kInvalidArgument, std::move(m)}; }
Status OutOfRange(std::string m) { return {ErrorCode::kOutOfRange, std::move(m)}; }
Status NotFound(std::string m) { return {ErrorCode::kNotFound, std::move(m)}; }
Status ParseError(std::string m) { return {ErrorCode::kParse, std::move(m)}; }
Status IoError(std::string m) { return {ErrorCode::kIo, std::move(m)}; }
Status Unsupported(std::string m) { return {ErrorCode::kUnsupported, std::move(m)}; }
Status ResourceExhausted(std::string m) { return {ErrorCode::kResourceExhausted, std::move(m)}; }
Status FailedPrecondition(std::string m) { return {ErrorCode::kFailedPrecondition, std::move(m)}; }
Status Timeout(std::string m) { return {ErrorCode::kTimeout, std::move(m)}; }
Status DeviceError(std::string m) { return {ErrorCode::kDevice, std::move(m)}; }
Status Disconnected(std::string m) { return {ErrorCode::kDisconnected, std::move(m)}; }
Status Cancelled(std::string m) { return {ErrorCode::kCancelled, std::move(m)}; }
Status ProtocolError(std::string m) { return {ErrorCode::kProtocol, std::move(m)}; }
Status InternalError(std::string m) { return {ErrorCode::kInternal, std::move(m)}; }

Status ErrnoError(std::string_view what, std::string_view path, int errno_value) {
  std::string m(what);
  m += " '";
  m += path;
  m += "': ";
  m += std::strerror(errno_value);
  return IoError(std::move(m));
}

}  // namespace fro
