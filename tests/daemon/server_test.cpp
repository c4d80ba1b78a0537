// The control socket under abuse: malformed, oversized and half-sent requests, vanishing clients,
// many clients at once, permissions, and the loopback listener's token.
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <thread>

#include <gtest/gtest.h>

#include "daemon/client.h"
#include "daemon/server.h"

namespace fro::daemon {
namespace {

using namespace std::chrono_literals;

std::string temp_socket(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("fro-test-" + std::to_string(::getpid()) + "-" + name + ".sock")).string();
}

// A server on its own thread with an echoing handler.
class ServerFixture : public ::testing::Test {
 protected:
  void start(ServerOptions options = {}) {
    if (options.socket_path.empty()) options.socket_path = temp_socket(::testing::UnitTest::GetInstance()->current_test_info()->name());
    auto s = Server::create(options, [this](Session& session, const Request& r) -> nlohmann::json {
      ++handled_;
      if (r.cmd == "subscribe") {
        session.topics.insert("frame");
        return {{"class", "SUBSCRIBED"}};
      }
      if (r.cmd == "throw") throw std::runtime_error("boom");
      return {{"class", "ECHO"}, {"cmd", r.cmd}, {"client", session.id}};
    });
    ASSERT_TRUE(s.ok()) << s.status().to_string();
    server_ = std::move(*s);
    thread_ = std::thread([this] { run_status_ = server_->run(); });
  }
  void TearDown() override {
    if (server_) server_->request_stop();
    if (thread_.joinable()) thread_.join();
    EXPECT_TRUE(run_status_.ok()) << run_status_.to_string();
  }
  std::unique_ptr<Client> connect() {
    auto c = Client::connect_unix(server_->socket_path());
    EXPECT_TRUE(c.ok()) << c.status().to_string();
    return c.ok() ? std::move(*c) : nullptr;
  }
  void expect_alive() {
    auto c = connect();
    ASSERT_TRUE(c);
    auto r = c->call({{"cmd", "ping"}}, 2s);
    ASSERT_TRUE(r.ok()) << r.status().to_string();
    EXPECT_EQ((*r)["class"], "ECHO");
  }

  std::unique_ptr<Server> server_;
  std::thread thread_;
  Status run_status_;
  std::atomic<int> handled_{0};
};

TEST_F(ServerFixture, SendsVersionOnConnectAndEchoesIds) {
  start();
  auto c = connect();
  ASSERT_TRUE(c);
  EXPECT_EQ(c->version()["class"], "VERSION");
  EXPECT_EQ(c->version()["proto_major"], kProtocolMajor);
  ASSERT_TRUE(c->send({{"cmd", "x"}, {"id", "abc"}}).ok());
  auto r = c->read(2s);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ((*r)["id"], "abc");
  EXPECT_EQ((*r)["class"], "ECHO");
}

// A client polling with a very short timeout (froctl's interactive loop reads with 1 ms between
// keys) still receives what has arrived: the socket is read at least once per call. Before, a 1 ms
// timeout ran out before the first poll and such a loop never saw a message.
TEST_F(ServerFixture, ShortReadTimeoutsStillReceiveWhatHasArrived) {
  start();
  auto c = connect();
  ASSERT_TRUE(c);
  ASSERT_TRUE(c->send({{"cmd", "x"}, {"id", 7}}).ok());
  std::this_thread::sleep_for(200ms);  // the reply is waiting in the socket
  Result<nlohmann::json> r = c->read(1ms);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_EQ((*r)["id"], 7);
  Result<nlohmann::json> none = c->read(0ms);
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.status().code(), ErrorCode::kTimeout);
}

TEST_F(ServerFixture, SocketHasMode0660) {
  start();
  struct stat st {};
  ASSERT_EQ(::stat(server_->socket_path().c_str(), &st), 0);
  EXPECT_TRUE(S_ISSOCK(st.st_mode));
  EXPECT_EQ(st.st_mode & 0777, 0660u);
}

TEST_F(ServerFixture, MalformedRequestsGetErrorsAndTheServerKeepsServing) {
  start();
  auto c = connect();
  ASSERT_TRUE(c);
  for (const char* bad : {"not json\n", "{\"cmd\":\n", "[1,2,3]\n", "{\"nocmd\":1}\n", "{\"cmd\":42}\n", "\x01\x02\xff\n"}) {
    ASSERT_TRUE(c->send_raw(bad).ok());
    auto r = c->read(2s);
    ASSERT_TRUE(r.ok()) << bad;
    EXPECT_EQ((*r)["class"], "ERROR") << bad;
    EXPECT_FALSE((*r)["message"].get<std::string>().empty());
  }
  // The same connection still works, and so do new ones.
  auto ok = c->call({{"cmd", "ping"}}, 2s);
  ASSERT_TRUE(ok.ok());
  expect_alive();
  EXPECT_EQ(server_->stats().errors_sent, 6u);
}

TEST_F(ServerFixture, HandlerExceptionsBecomeErrors) {
  start();
  auto c = connect();
  auto r = c->call({{"cmd", "throw"}}, 2s);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), ErrorCode::kInternal);
  expect_alive();
}

TEST_F(ServerFixture, OversizedRequestIsRefusedWithoutBufferingIt) {
  ServerOptions o;
  o.max_request_bytes = 1024;
  start(o);
  auto c = connect();
  ASSERT_TRUE(c);
  std::string huge = "{\"cmd\":\"" + std::string(200000, 'a') + "\"}\n";
  ASSERT_TRUE(c->send_raw(huge).ok());
  auto r = c->read(3s);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_EQ((*r)["class"], "ERROR");
  EXPECT_EQ((*r)["code"], "resource_exhausted");
  EXPECT_NE((*r)["message"].get<std::string>().find("1024"), std::string::npos);
  auto ok = c->call({{"cmd", "after"}}, 2s);
  ASSERT_TRUE(ok.ok()) << ok.status().to_string();
  EXPECT_EQ((*ok)["cmd"], "after");
}

TEST_F(ServerFixture, HalfSentRequestTimesOutWithAnError) {
  ServerOptions o;
  o.partial_request_timeout = 150ms;
  start(o);
  auto c = connect();
  ASSERT_TRUE(c);
  ASSERT_TRUE(c->send_raw("{\"cmd\":\"sta").ok());
  auto r = c->read(3s);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ((*r)["class"], "ERROR");
  EXPECT_EQ((*r)["code"], "protocol_error");
  EXPECT_NE((*r)["message"].get<std::string>().find("incomplete"), std::string::npos);
  auto ok = c->call({{"cmd", "ping"}}, 2s);
  ASSERT_TRUE(ok.ok());
}

TEST_F(ServerFixture, HalfSentRequestThenShutdownOfWritingSideIsAnswered) {
  start();
  auto c = connect();
  ASSERT_TRUE(c->send_raw("{\"cmd\":\"status\"").ok());
  ::shutdown(c->fd(), SHUT_WR);
  auto r = c->read(2s);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_EQ((*r)["class"], "ERROR");
  expect_alive();
}

TEST_F(ServerFixture, ClientVanishingMidStreamOfEventsIsForgotten) {
  start();
  {
    auto c = connect();
    ASSERT_TRUE(c->call({{"cmd", "subscribe"}}, 2s).ok());
    for (int i = 0; i < 100; ++i) server_->publish("frame", {{"class", "FRAME"}, {"index", i}});
    // c goes away here with events in flight.
  }
  for (int i = 0; i < 1000; ++i) server_->publish("frame", {{"class", "FRAME"}, {"index", i}});
  expect_alive();
  for (int i = 0; i < 50 && server_->stats().clients_now > 0; ++i) std::this_thread::sleep_for(10ms);
  EXPECT_EQ(server_->stats().clients_now, 0u);
}

TEST_F(ServerFixture, SlowReaderLosesEventsNotTheDaemon) {
  ServerOptions o;
  o.max_pending_output_bytes = 4096;
  o.disconnect_output_bytes = 1u << 20;
  start(o);
  auto slow = connect();
  ASSERT_TRUE(slow->call({{"cmd", "subscribe"}}, 2s).ok());
  const std::string pad(512, 'p');
  for (int i = 0; i < 5000; ++i) server_->publish("frame", {{"class", "FRAME"}, {"index", i}, {"pad", pad}});
  expect_alive();
  for (int i = 0; i < 100 && server_->stats().events_dropped == 0; ++i) std::this_thread::sleep_for(10ms);
  EXPECT_GT(server_->stats().events_dropped, 0u);
  // What did arrive is whole lines, in order.
  int64_t last = -1;
  int received = 0;
  for (;;) {
    auto e = slow->read(300ms);
    if (!e.ok()) break;
    ASSERT_EQ((*e)["class"], "FRAME");
    EXPECT_GT((*e)["index"].get<int64_t>(), last);
    last = (*e)["index"].get<int64_t>();
    ++received;
  }
  EXPECT_GT(received, 0);
  EXPECT_LT(received, 5000);
}

TEST_F(ServerFixture, FiftyClientsAtOnce) {
  start();
  std::vector<std::thread> threads;
  std::atomic<int> ok{0};
  for (int t = 0; t < 50; ++t) {
    threads.emplace_back([&] {
      auto c = Client::connect_unix(server_->socket_path());
      if (!c.ok()) return;
      for (int i = 0; i < 20; ++i)
        if (!(*c)->call({{"cmd", "status"}}, 5s).ok()) return;
      ++ok;
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(ok.load(), 50);
  EXPECT_EQ(server_->stats().clients_total, 50u);
}

TEST_F(ServerFixture, TooManyClientsAreToldSo) {
  ServerOptions o;
  o.max_clients = 2;
  start(o);
  auto a = connect(), b = connect();
  ASSERT_TRUE(a && b);
  auto third = Client::connect_unix(server_->socket_path());
  ASSERT_FALSE(third.ok());  // the first message it gets is an ERROR, not VERSION
  a.reset();
  for (int i = 0; i < 50 && server_->stats().clients_now > 1; ++i) std::this_thread::sleep_for(10ms);
  expect_alive();
}

TEST_F(ServerFixture, StaleSocketFileIsReplacedButALiveOneIsNot) {
  start();
  ServerOptions second;
  second.socket_path = server_->socket_path();
  auto again = Server::create(second, [](Session&, const Request&) { return nlohmann::json{{"class", "X"}}; });
  ASSERT_FALSE(again.ok());
  EXPECT_EQ(again.status().code(), ErrorCode::kFailedPrecondition);
  expect_alive();

  // A socket file with nobody behind it (a daemon that was killed) is taken over.
  const std::string stale = temp_socket("stale");
  {
    int fd = ::socket(AF_UNIX, SOCK_STREAM, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, stale.c_str(), sizeof addr.sun_path - 1);
    ::unlink(stale.c_str());
    ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
    ::close(fd);
  }
  ServerOptions third;
  third.socket_path = stale;
  auto taken = Server::create(third, [](Session&, const Request&) { return nlohmann::json{{"class", "X"}}; });
  EXPECT_TRUE(taken.ok()) << taken.status().to_string();
}

TEST_F(ServerFixture, LoopbackListenerRequiresTheToken) {
  ServerOptions o;
  o.tcp = TcpListenOptions{"127.0.0.1", 0, "0123456789abcdef-token"};
  start(o);
  ASSERT_GT(server_->tcp_port(), 0);
  auto good = Client::connect_tcp("127.0.0.1", server_->tcp_port(), "0123456789abcdef-token");
  ASSERT_TRUE(good.ok()) << good.status().to_string();
  EXPECT_TRUE((*good)->call({{"cmd", "ping"}}, 2s).ok());

  auto bad = Client::connect_tcp("127.0.0.1", server_->tcp_port(), "wrong-token-wrong-token");
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), ErrorCode::kFailedPrecondition);
  expect_alive();
}

TEST(ServerOptions, RefusesNonLoopbackHostsAndShortTokens) {
  ServerOptions o;
  o.socket_path = "/tmp/x.sock";
  o.tcp = TcpListenOptions{"0.0.0.0", 7000, "0123456789abcdef"};
  EXPECT_EQ(validate(o).code(), ErrorCode::kInvalidArgument);
  o.tcp = TcpListenOptions{"192.168.1.2", 7000, "0123456789abcdef"};
  EXPECT_FALSE(validate(o).ok());
  o.tcp = TcpListenOptions{"127.0.0.1", 7000, "short"};
  EXPECT_FALSE(validate(o).ok());
  o.tcp = TcpListenOptions{"127.0.0.1", 7000, "0123456789abcdef"};
  EXPECT_TRUE(validate(o).ok());
  o.socket_path = std::string(200, 'x');
  EXPECT_FALSE(validate(o).ok());
}

TEST(DefaultSocketPath, FollowsXdgRuntimeDir) {
  const char* old = std::getenv("XDG_RUNTIME_DIR");
  std::string saved = old ? old : "";
  ::setenv("XDG_RUNTIME_DIR", "/run/user/4242", 1);
  EXPECT_EQ(default_socket_path(), "/run/user/4242/frod.sock");
  ::unsetenv("XDG_RUNTIME_DIR");
  EXPECT_NE(default_socket_path().find("frod"), std::string::npos);
  if (old) ::setenv("XDG_RUNTIME_DIR", saved.c_str(), 1);
}

}  // namespace
}  // namespace fro::daemon
