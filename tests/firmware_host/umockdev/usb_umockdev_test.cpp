#include <gtest/gtest.h>
TEST(Placeholder, Nothing) { GTEST_SKIP() << "written next"; }
