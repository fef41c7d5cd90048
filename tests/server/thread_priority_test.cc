#include "server/thread_priority.h"

#include <thread>

#include "gtest/gtest.h"

namespace don::server {
namespace {

TEST(ThreadPriorityTest, LowersOnlyTheCallingThreadAndItsChildren) {
  const int main_nice = ThreadNice();
  int worker_nice = -100, child_nice = -100, again_nice = -100;
  std::thread worker([&] {
    ASSERT_TRUE(LowerThreadPriority(5).ok());
    worker_nice = ThreadNice();
    std::thread child([&] { child_nice = ThreadNice(); });  // inherits the worker's value
    child.join();
    ASSERT_TRUE(LowerThreadPriority(5).ok());  // relative to the process: no further change
    again_nice = ThreadNice();
  });
  worker.join();
  EXPECT_EQ(worker_nice, std::min(19, main_nice + 5));
  EXPECT_EQ(child_nice, worker_nice);
  EXPECT_EQ(again_nice, worker_nice);
  EXPECT_EQ(ThreadNice(), main_nice);
  EXPECT_FALSE(LowerThreadPriority(20).ok());
  EXPECT_FALSE(LowerThreadPriority(-1).ok());
}

}  // namespace
}  // namespace don::server
