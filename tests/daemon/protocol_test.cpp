#include <gtest/gtest.h>

#include "daemon/protocol.h"
#include "daemon/requests.h"

namespace fro::daemon {
namespace {

TEST(LineFramer, SplitsLinesAcrossFeeds) {
  LineFramer f(64);
  auto a = f.feed("{\"cmd\":\"st");
  EXPECT_TRUE(a.empty());
  EXPECT_EQ(f.pending_bytes(), 10u);
  auto b = f.feed("atus\"}\n{\"cmd\":\"x\"}\r\n");
  ASSERT_EQ(b.size(), 2u);
  EXPECT_EQ(b[0].line, "{\"cmd\":\"status\"}");
  EXPECT_EQ(b[1].line, "{\"cmd\":\"x\"}");  // CRLF tolerated
  EXPECT_EQ(f.pending_bytes(), 0u);
}

TEST(LineFramer, OversizedLineIsSkippedToItsNewlineWithoutBuffering) {
  LineFramer f(16);
  auto a = f.feed(std::string(40, 'x'));
  EXPECT_TRUE(a.empty());
  EXPECT_TRUE(f.skipping());
  EXPECT_EQ(f.pending_bytes(), 0u);
  auto b = f.feed(std::string(10, 'y') + "\nok\n");
  ASSERT_EQ(b.size(), 2u);
  EXPECT_TRUE(b[0].oversized);
  EXPECT_EQ(b[0].dropped_bytes, 50u);
  EXPECT_FALSE(b[1].oversized);
  EXPECT_EQ(b[1].line, "ok");
}

TEST(LineFramer, ExactlyTheLimitIsAccepted) {
  LineFramer f(4);
  auto a = f.feed("abcd\nabcde\n");
  ASSERT_EQ(a.size(), 2u);
  EXPECT_FALSE(a[0].oversized);
  EXPECT_TRUE(a[1].oversized);
}

TEST(ParseRequest, NamesWhatIsWrong) {
  auto bad_json = parse_request("{\"cmd\":");
  ASSERT_FALSE(bad_json.ok());
  EXPECT_EQ(bad_json.status().code(), ErrorCode::kParse);
  EXPECT_NE(bad_json.status().message().find("request"), std::string::npos);

  auto not_object = parse_request("[1,2]");
  ASSERT_FALSE(not_object.ok());
  EXPECT_NE(not_object.status().message().find("must be a JSON object"), std::string::npos);

  auto no_cmd = parse_request("{\"id\":1}");
  ASSERT_FALSE(no_cmd.ok());
  EXPECT_NE(no_cmd.status().message().find("request.cmd"), std::string::npos);

  auto bad_id = parse_request("{\"cmd\":\"status\",\"id\":[1]}");
  ASSERT_FALSE(bad_id.ok());
  EXPECT_NE(bad_id.status().message().find("request.id"), std::string::npos);

  auto good = parse_request("{\"cmd\":\"status\",\"id\":7}");
  ASSERT_TRUE(good.ok());
  EXPECT_EQ(good->cmd, "status");
  EXPECT_EQ(good->id, 7);
}

TEST(ErrorReply, CarriesClassCodeMessageAndId) {
  auto r = error_reply(InvalidArgument("solve.iters: bad"), 3);
  EXPECT_EQ(r["class"], "ERROR");
  EXPECT_EQ(r["code"], "invalid_argument");
  EXPECT_EQ(r["message"], "solve.iters: bad");
  EXPECT_EQ(r["id"], 3);
  EXPECT_FALSE(error_reply(Cancelled("x")).contains("id"));
}

TEST(ToLine, NeverThrowsOnInvalidUtf8) {
  nlohmann::json j = {{"class", "X"}, {"s", std::string("\xff\xfe")}};
  std::string line;
  EXPECT_NO_THROW(line = to_line(j));
  EXPECT_EQ(line.back(), '\n');
}

Request req(const std::string& text) {
  auto r = parse_request(text);
  EXPECT_TRUE(r.ok()) << r.status().to_string();
  return r.ok() ? *r : Request{};
}

TEST(Requests, UnknownKeysAreRefusedByName) {
  auto r = parse_solve(req(R"({"cmd":"solve","id":1,"methd":"fro"})"));
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("solve.methd: unknown key"), std::string::npos) << r.status().message();
  EXPECT_FALSE(parse_no_fields(req(R"({"cmd":"status","x":1})")).ok());
  EXPECT_TRUE(parse_no_fields(req(R"({"cmd":"status","id":"abc"})")).ok());
}

TEST(Requests, ChoicesAndRangesAreChecked) {
  auto m = parse_solve(req(R"({"cmd":"solve","method":"magic"})"));
  ASSERT_FALSE(m.ok());
  EXPECT_NE(m.status().message().find("fro, ro, lfs, blend"), std::string::npos);
  auto it = parse_solve(req(R"({"cmd":"solve","iters":-3})"));
  ASSERT_FALSE(it.ok());
  EXPECT_NE(it.status().message().find("solve.iters"), std::string::npos);
  auto ok = parse_solve(req(R"({"cmd":"solve","method":"lfs","weights":"acuity","iters":5})"));
  ASSERT_TRUE(ok.ok()) << ok.status().to_string();
  EXPECT_EQ(ok->method, "lfs");
  EXPECT_EQ(ok->iterations, 5);
}

TEST(Requests, SweepNeedsAnglesAndAnOutputFolder) {
  EXPECT_FALSE(parse_sweep(req(R"({"cmd":"sweep","out_dir":"x"})")).ok());
  EXPECT_FALSE(parse_sweep(req(R"({"cmd":"sweep","angles_deg":[],"out_dir":"x"})")).ok());
  EXPECT_FALSE(parse_sweep(req(R"({"cmd":"sweep","angles_deg":[0,"5"],"out_dir":"x"})")).ok());
  auto s = parse_sweep(req(R"({"cmd":"sweep","angles_deg":[-5,0,5],"focus_d":[0.4,1.0],"methods":["fro","ro"],"out_dir":"o"})"));
  ASSERT_TRUE(s.ok()) << s.status().to_string();
  EXPECT_EQ(s->angles_deg.size(), 3u);
  EXPECT_EQ(s->methods.size(), 2u);
}

TEST(Requests, StageMoveNeedsAnAngle) {
  EXPECT_FALSE(parse_stage(req(R"({"cmd":"stage","action":"move"})")).ok());
  EXPECT_FALSE(parse_stage(req(R"({"cmd":"stage","action":"spin"})")).ok());
  auto m = parse_stage(req(R"({"cmd":"stage","action":"move","angle_deg":5})"));
  ASSERT_TRUE(m.ok());
  EXPECT_DOUBLE_EQ(m->angle_deg, 5);
  // status takes no angle: a stray one is an unknown key, not ignored.
  EXPECT_FALSE(parse_stage(req(R"({"cmd":"stage","action":"status","angle_deg":5})")).ok());
}

TEST(Requests, SubscribeDefaultsToEveryTopicAndRefusesUnknownOnes) {
  auto all = parse_subscribe(req(R"({"cmd":"subscribe"})"));
  ASSERT_TRUE(all.ok());
  EXPECT_EQ(all->events.size(), event_topics().size());
  EXPECT_FALSE(parse_subscribe(req(R"({"cmd":"subscribe","events":["gossip"]})")).ok());
}

TEST(Requests, StreamSequenceNeedsItsFolder) {
  EXPECT_FALSE(parse_stream_start(req(R"({"cmd":"stream_start","source":"sequence"})")).ok());
  EXPECT_FALSE(parse_stream_start(req(R"({"cmd":"stream_start","fps":-1})")).ok());
  EXPECT_TRUE(parse_stream_start(req(R"({"cmd":"stream_start","source":"animated","fps":10,"duration_s":2})")).ok());
}

}  // namespace
}  // namespace fro::daemon
