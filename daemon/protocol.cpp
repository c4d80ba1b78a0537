#include "daemon/protocol.h"

#include "core/json_fields.h"

namespace fro::daemon {

std::vector<LineFramer::Item> LineFramer::feed(std::string_view bytes) {
  std::vector<Item> out;
  while (!bytes.empty()) {
    const size_t nl = bytes.find('\n');
    const std::string_view chunk = bytes.substr(0, nl);
    if (skipping_) {
      skipped_ += chunk.size();
    } else if (partial_.size() + chunk.size() > max_) {
      // Over the limit: stop buffering now; the rest of the line is skipped.
      skipping_ = true;
      skipped_ = partial_.size() + chunk.size();
      partial_.clear();
      partial_.shrink_to_fit();
    } else {
      partial_.append(chunk);
    }
    if (nl == std::string_view::npos) break;
    bytes.remove_prefix(nl + 1);
    Item item;
    if (skipping_) {
      item.oversized = true;
      item.dropped_bytes = skipped_;
      skipping_ = false;
      skipped_ = 0;
    } else {
      item.line = std::move(partial_);
      partial_.clear();
      if (!item.line.empty() && item.line.back() == '\r') item.line.pop_back();  // tolerate CRLF (telnet, nc -C)
    }
    out.push_back(std::move(item));
  }
  return out;
}

void LineFramer::discard_partial() {
  partial_.clear();
  skipping_ = false;
  skipped_ = 0;
}

Result<Request> parse_request(std::string_view line) {
  FRO_ASSIGN_OR_RETURN(nlohmann::json body, parse_json(line, "request"));
  if (!body.is_object()) return ParseError(std::string("request: must be a JSON object, got ") + body.type_name());
  Request request;
  auto cmd = body.find("cmd");
  if (cmd == body.end()) return ParseError("request.cmd: missing (required)");
  if (!cmd->is_string()) return ParseError(std::string("request.cmd: must be a string, got ") + cmd->type_name());
  request.cmd = cmd->get<std::string>();
  if (auto id = body.find("id"); id != body.end()) {
    if (!id->is_number_integer() && !id->is_string())
      return ParseError(std::string("request.id: must be an integer or a string, got ") + id->type_name());
    request.id = *id;
  }
  request.body = std::move(body);
  return request;
}

nlohmann::json error_reply(const Status& status, const nlohmann::json& id) {
  nlohmann::json reply = {{"class", "ERROR"}, {"code", std::string(error_code_name(status.code()))}, {"message", status.message()}};
  if (!id.is_null()) reply["id"] = id;
  return reply;
}

nlohmann::json version_object() {
  return {{"class", "VERSION"}, {"daemon", "frod"}, {"release", "0.1.0"}, {"proto_major", kProtocolMajor},
          {"proto_minor", kProtocolMinor}};
}

std::string to_line(const nlohmann::json& message) {
  std::string line = message.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  line.push_back('\n');
  return line;
}

}  // namespace fro::daemon
