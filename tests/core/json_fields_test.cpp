#include "core/json_fields.h"

#include <gtest/gtest.h>

namespace fro {
namespace {

TEST(JsonFields, ReadsRequiredAndOptionalFields) {
  auto j = nlohmann::json::parse(R"({"image":"a.png","depth_d":1.5})");
  JsonFields f(j, "planes[0]");
  EXPECT_EQ(f.string("image"), "a.png");
  EXPECT_DOUBLE_EQ(f.number("depth_d", {.min = 0}), 1.5);
  EXPECT_DOUBLE_EQ(f.number_or("fov_deg", 38.0), 38.0);
  EXPECT_TRUE(f.finish().ok());
}

TEST(JsonFields, NamesTheFieldOfTheFirstError) {
  auto j = nlohmann::json::parse(R"({"image":"a.png","depth_d":-1})");
  JsonFields f(j, "planes[0]");
  f.string("image");
  f.number("depth_d", {.min = 0});
  Status s = f.finish();
  EXPECT_EQ(s.code(), ErrorCode::kParse);
  EXPECT_EQ(s.message(), "planes[0].depth_d: must be >= 0, got -1");
}

TEST(JsonFields, RefusesUnknownKeysAndWrongTypes) {
  auto j = nlohmann::json::parse(R"({"image":"a.png","dept_d":1})");
  JsonFields f(j, "");
  f.string("image");
  f.number_or("depth_d", 1.0);
  EXPECT_EQ(f.finish().message(), "dept_d: unknown key");

  auto k = nlohmann::json::parse(R"({"image":3})");
  JsonFields g(k, "scene");
  g.string("image");
  EXPECT_EQ(g.finish().message(), "scene.image: must be a string, got number");
}

TEST(JsonFields, MissingRequiredFieldAndNonObject) {
  auto j = nlohmann::json::parse(R"({})");
  JsonFields f(j, "rig");
  f.number("depth_d");
  EXPECT_EQ(f.finish().message(), "rig.depth_d: missing (required)");
  auto a = nlohmann::json::parse("[1,2]");
  JsonFields g(a, "rig");
  EXPECT_FALSE(g.finish().ok());
}

TEST(ParseJson, SyntaxErrorNamesTheSourceAndOffset) {
  auto r = parse_json(R"({"a": )", "x.json");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("x.json: not valid JSON at byte"), std::string::npos);
}

}  // namespace
}  // namespace fro
