// Before a run starts, its fixed TCP ports must be free: a busy one is named with its holder.
#include "deploy/port_check.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <fstream>
#include <string>

namespace polyak::deploy {
namespace {
using ::testing::AllOf;
using ::testing::HasSubstr;

// A socket listening on 127.0.0.1 at a port the kernel picks; closed with the object.
struct Listener {
  Listener() {
    fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t n = sizeof a;
    if (fd < 0 || ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || ::listen(fd, 1) != 0 ||
        ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &n) != 0) {
      ADD_FAILURE() << "cannot listen on loopback";
    }
    port = ntohs(a.sin_port);
  }
  ~Listener() { ::close(fd); }
  int fd = -1;
  int port = 0;
};

std::string own_name() {
  std::ifstream comm("/proc/self/comm");
  std::string name;
  std::getline(comm, name);
  return name;
}

TEST(PortCheckTest, APortSomeoneListensOnIsNamedWithItsHoldersPidAndName) {
  Listener held;
  const auto busy = first_busy_port("127.0.0.1", {held.port});
  ASSERT_TRUE(busy);
  EXPECT_THAT(*busy, AllOf(HasSubstr("port " + std::to_string(held.port) + " on 127.0.0.1 is in use"),
                           HasSubstr("pid " + std::to_string(getpid()) + " (" + own_name() + ")")));
  EXPECT_EQ(describe_port_holder(held.port), "pid " + std::to_string(getpid()) + " (" + own_name() + ")");
}

TEST(PortCheckTest, TheFirstBusyPortOfSeveralIsTheOneNamed) {
  Listener held;
  int free_port = 0;
  {
    Listener briefly;  // a port nobody holds once this closes
    free_port = briefly.port;
  }
  const auto busy = first_busy_port("127.0.0.1", {free_port, held.port});
  ASSERT_TRUE(busy);
  EXPECT_THAT(*busy, HasSubstr("port " + std::to_string(held.port) + " "));
  EXPECT_FALSE(first_busy_port("127.0.0.1", {free_port}));  // and a free one passes (checking it leaves it free)
  EXPECT_FALSE(first_busy_port("127.0.0.1", {free_port}));
}

TEST(PortCheckTest, AHostThatDoesNotResolveIsSaidSo) {
  const auto busy = first_busy_port("no.such.host.invalid", {5600});
  ASSERT_TRUE(busy);
  EXPECT_THAT(*busy, AllOf(HasSubstr("network.host no.such.host.invalid"), HasSubstr("does not resolve")));
}

}  // namespace
}  // namespace polyak::deploy
