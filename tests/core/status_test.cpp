#include "core/status.h"

#include <gtest/gtest.h>

namespace fro {
namespace {

Result<int> half(int x) {
  if (x % 2) return InvalidArgument("x is odd: " + std::to_string(x));
  return x / 2;
}

Result<int> quarter(int x) {
  FRO_ASSIGN_OR_RETURN(int h, half(x));
  FRO_ASSIGN_OR_RETURN(int q, half(h));
  return q;
}

TEST(Status, OkAndErrorsCarryCodeAndMessage) {
  EXPECT_TRUE(Status::Ok().ok());
  Status s = OutOfRange("gaze 95 deg");
  EXPECT_FALSE(s.ok());
  EXPECT_EQ(s.code(), ErrorCode::kOutOfRange);
  EXPECT_EQ(s.to_string(), "out_of_range: gaze 95 deg");
  EXPECT_EQ(s.with_context("scene.json").to_string(), "out_of_range: scene.json: gaze 95 deg");
}

TEST(Result, PropagatesTheFirstError) {
  EXPECT_EQ(*quarter(8), 2);
  Result<int> r = quarter(6);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().message(), "x is odd: 3");
  EXPECT_EQ(r.value_or(-1), -1);
}

}  // namespace
}  // namespace fro
