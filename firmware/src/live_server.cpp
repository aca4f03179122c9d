// The live view's server (live_server.hpp): websocketpp over standalone asio, nlohmann-json for
// the protocol's text messages. C++17 (see the header). Every client's state lives on the
// server thread; the other threads touch only the publish queue and the statistics, each under
// its own mutex.
#ifndef ASIO_STANDALONE
#define ASIO_STANDALONE
#endif
#include "linetrack/firmware/live_server.hpp"

#include <pthread.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <deque>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <thread>
#include <utility>
#include <websocketpp/config/asio_no_tls.hpp>
#include <websocketpp/server.hpp>

namespace linetrack::firmware {
namespace {

using Server = websocketpp::server<websocketpp::config::asio>;
using Hdl = websocketpp::connection_hdl;
using Json = nlohmann::json;

constexpr const char* kSubprotocol = "foxglove.websocket.v1";
constexpr std::uint8_t kMessageData = 0x01;

enum class Level : int { kInfo = 0, kWarning = 1, kError = 2 };

struct Message {
  std::size_t channel = 0;
  std::uint64_t time_ns = 0;
  std::string payload;
};

struct Client {
  std::size_t index = 0;                            ///< into LiveStats::clients
  std::map<std::uint32_t, std::size_t> by_id;       ///< subscription id -> channel
  std::map<std::size_t, std::uint32_t> by_channel;  ///< channel -> subscription id
};

void put_le(std::string& s, std::size_t at, std::uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) {
    s[at + static_cast<std::size_t>(i)] = static_cast<char>((v >> (8 * i)) & 0xFFU);
  }
}

std::string query_value(const std::string& resource, const std::string& key) {
  const std::size_t q = resource.find('?');
  if (q == std::string::npos) {
    return {};
  }
  std::size_t at = q + 1;
  while (at <= resource.size()) {
    std::size_t end = resource.find('&', at);
    if (end == std::string::npos) {
      end = resource.size();
    }
    const std::string pair = resource.substr(at, end - at);
    const std::size_t eq = pair.find('=');
    if (eq != std::string::npos && pair.substr(0, eq) == key) {
      return pair.substr(eq + 1);
    }
    at = end + 1;
  }
  return {};
}

bool same_token(const std::string& a, const std::string& b) {
  // Not by the first differing byte: the time a comparison takes tells nothing.
  unsigned diff = a.size() == b.size() ? 0U : 1U;
  for (std::size_t i = 0; i < a.size(); ++i) {
    diff |= static_cast<unsigned>(static_cast<unsigned char>(a[i]) ^
                                  static_cast<unsigned char>(i < b.size() ? b[i] : 0));
  }
  return diff == 0U;
}

}  // namespace

struct LiveServer::Impl {
  Impl(const LiveConfig& c, std::vector<LiveChannelSpec> specs)
      : config(c), channels(std::move(specs)), latest(channels.size()) {}

  LiveConfig config;
  std::vector<LiveChannelSpec> channels;
  Server server;
  std::uint16_t port = 0;
  std::thread thread;
  std::atomic<bool> finished{false};
  bool stopped = false;  // under queue_mutex
  bool closing = false;  // server thread: stop() has closed the connections
  std::string server_info;
  std::string advertise;

  // publish() -> server thread.
  std::mutex queue_mutex;
  std::deque<Message> queue;
  std::size_t queued_bytes = 0;
  bool drain_posted = false;

  // Server thread only.
  std::map<Hdl, Client, std::owner_less<Hdl>> clients;
  std::vector<std::shared_ptr<const Message>> latest;

  mutable std::mutex stats_mutex;
  LiveStats stats;

  /// A request not served: counted for its client and answered with a status.
  void refuse_request(const Hdl& h, const Client& c, Level level, const std::string& why) {
    {
      const std::lock_guard<std::mutex> lock(stats_mutex);
      ++stats.clients[c.index].refused_requests;
    }
    status(h, level, why);
  }

  /// Within the client's send buffer, or nothing waits for it (a message larger than the
  /// buffer then still goes to a client that keeps up).
  bool room_for(const Server::connection_type& con, std::size_t size) const {
    const std::size_t buffered = con.get_buffered_amount();
    return buffered == 0 || buffered + size <= config.send_buffer_bytes;
  }

  void status(const Hdl& h, Level level, const std::string& text) {
    const Json j = {{"op", "status"}, {"level", static_cast<int>(level)}, {"message", text}};
    // Replacing invalid UTF-8 (a client's op or id cut inside a character): dump never throws.
    send_text(h, j.dump(-1, ' ', false, Json::error_handler_t::replace));
  }

  bool send_text(const Hdl& h, const std::string& text) {
    websocketpp::lib::error_code ec;
    auto con = server.get_con_from_hdl(h, ec);
    if (ec || !room_for(*con, text.size())) {
      return false;
    }
    return !con->send(text, websocketpp::frame::opcode::text);
  }

  void send_message(const Hdl& h, Client& c, std::uint32_t subscription, const Message& m) {
    websocketpp::lib::error_code ec;
    auto con = server.get_con_from_hdl(h, ec);
    if (ec) {
      return;
    }
    const std::size_t size = 13 + m.payload.size();
    const bool room = room_for(*con, size);
    if (room) {
      std::string frame(size, '\0');
      frame[0] = static_cast<char>(kMessageData);
      put_le(frame, 1, subscription, 4);
      put_le(frame, 5, m.time_ns, 8);
      std::memcpy(frame.data() + 13, m.payload.data(), m.payload.size());
      ec = con->send(frame, websocketpp::frame::opcode::binary);
    }
    const std::lock_guard<std::mutex> lock(stats_mutex);
    LiveClientStats& s = stats.clients[c.index];
    ++(room && !ec ? s.sent : s.dropped);
  }

  void refuse(const Hdl& h, const std::string& why, websocketpp::close::status::value code) {
    status(h, Level::kError, why);
    websocketpp::lib::error_code ec;
    server.close(h, code, why.substr(0, 120), ec);
    const std::lock_guard<std::mutex> lock(stats_mutex);
    ++stats.clients_refused;
  }

  void on_open(const Hdl& h) {
    auto con = server.get_con_from_hdl(h);
    if (closing) {  // its handshake ended after stop() closed the others
      websocketpp::lib::error_code ec;
      server.close(h, websocketpp::close::status::going_away, "linetrack stops", ec);
      return;
    }
    if (!config.token.empty() &&
        !same_token(query_value(con->get_resource(), "token"), config.token)) {
      refuse(h, "this server requires a token: connect to ws://HOST:PORT/?token=TOKEN",
             websocketpp::close::status::policy_violation);
      return;
    }
    if (clients.size() >= config.max_clients) {
      refuse(h,
             "too many clients: this server serves " + std::to_string(config.max_clients) +
                 " at a time (live.max_clients); try again later",
             websocketpp::close::status::try_again_later);
      return;
    }
    Client c;
    {
      const std::lock_guard<std::mutex> lock(stats_mutex);
      c.index = stats.clients.size();
      LiveClientStats s;
      s.remote = con->get_remote_endpoint();
      s.open = true;
      stats.clients.push_back(s);
      ++stats.clients_accepted;
    }
    clients.emplace(h, std::move(c));
    send_text(h, server_info);
    send_text(h, advertise);
  }

  void on_close(const Hdl& h) {
    const auto it = clients.find(h);
    if (it == clients.end()) {
      return;
    }
    {
      const std::lock_guard<std::mutex> lock(stats_mutex);
      stats.clients[it->second.index].open = false;
    }
    clients.erase(it);
  }

  void on_message(const Hdl& h, const Server::message_ptr& msg) {
    // websocketpp does not catch what a handler throws: it would end the server for everyone.
    try {
      handle(h, msg);
    } catch (const std::exception& e) {
      const auto it = clients.find(h);
      if (it != clients.end()) {
        refuse_request(h, it->second, Level::kError,
                       std::string("request not served: ") + e.what());
      }
    }
  }

  void handle(const Hdl& h, const Server::message_ptr& msg) {
    const auto it = clients.find(h);
    if (it == clients.end()) {
      return;  // refused, closing
    }
    Client& c = it->second;
    if (msg->get_opcode() != websocketpp::frame::opcode::text) {
      refuse_request(h, c, Level::kError,
                     "binary messages from clients are not accepted (no clientPublish capability)");
      return;
    }
    const Json j = Json::parse(msg->get_payload(), nullptr, false);
    if (j.is_discarded() || !j.is_object()) {
      refuse_request(h, c, Level::kError, "malformed request: not a JSON object");
      return;
    }
    const auto op = j.find("op");
    if (op == j.end() || !op->is_string()) {
      refuse_request(h, c, Level::kError, "malformed request: no string field 'op'");
      return;
    }
    const std::string name = op->get<std::string>();
    if (name == "subscribe") {
      subscribe(h, c, j);
    } else if (name == "unsubscribe") {
      unsubscribe(h, c, j);
    } else {
      refuse_request(
          h, c, Level::kWarning,
          "op '" + name.substr(0, 64) +
              "' is not served here (this server offers subscribe and unsubscribe only)");
    }
  }

  void subscribe(const Hdl& h, Client& c, const Json& j) {
    const auto subs = j.find("subscriptions");
    if (subs == j.end() || !subs->is_array()) {
      refuse_request(h, c, Level::kError, "subscribe: no array 'subscriptions'");
      return;
    }
    for (const Json& s : *subs) {
      const auto id = s.is_object() ? s.find("id") : s.end();
      const auto channel = s.is_object() ? s.find("channelId") : s.end();
      if (!s.is_object() || id == s.end() || channel == s.end() || !id->is_number_unsigned() ||
          !channel->is_number_unsigned() || id->get<std::uint64_t>() > 0xFFFFFFFFU) {
        refuse_request(
            h, c, Level::kError,
            "subscribe: each subscription needs an unsigned 32-bit 'id' and a 'channelId'");
        continue;
      }
      const auto sid = static_cast<std::uint32_t>(id->get<std::uint64_t>());
      const std::uint64_t ch = channel->get<std::uint64_t>();
      if (ch == 0 || ch > channels.size()) {
        refuse_request(h, c, Level::kWarning, "subscribe: no channel " + std::to_string(ch));
        continue;
      }
      const std::size_t index = static_cast<std::size_t>(ch) - 1;
      if (c.by_id.count(sid) != 0) {
        refuse_request(h, c, Level::kError,
                       "subscribe: subscription id " + std::to_string(sid) + " is in use");
        continue;
      }
      if (c.by_channel.count(index) != 0) {
        refuse_request(h, c, Level::kError,
                       "subscribe: channel " + std::to_string(ch) + " is subscribed already (id " +
                           std::to_string(c.by_channel[index]) + ")");
        continue;
      }
      c.by_id[sid] = index;
      c.by_channel[index] = sid;
      {
        const std::lock_guard<std::mutex> lock(stats_mutex);
        ++stats.subscriptions;
      }
      if (latest[index]) {
        send_message(h, c, sid, *latest[index]);  // the current state, at once
      }
    }
  }

  void unsubscribe(const Hdl& h, Client& c, const Json& j) {
    const auto ids = j.find("subscriptionIds");
    if (ids == j.end() || !ids->is_array()) {
      refuse_request(h, c, Level::kError, "unsubscribe: no array 'subscriptionIds'");
      return;
    }
    for (const Json& id : *ids) {
      const auto found = id.is_number_unsigned() && id.get<std::uint64_t>() <= 0xFFFFFFFFU
                             ? c.by_id.find(static_cast<std::uint32_t>(id.get<std::uint64_t>()))
                             : c.by_id.end();
      if (found == c.by_id.end()) {
        refuse_request(h, c, Level::kWarning,
                       "unsubscribe: no subscription " + id.dump().substr(0, 32));
        continue;
      }
      c.by_channel.erase(found->second);
      c.by_id.erase(found);
    }
  }

  void drain() {
    std::deque<Message> batch;
    {
      const std::lock_guard<std::mutex> lock(queue_mutex);
      batch.swap(queue);
      queued_bytes = 0;
      drain_posted = false;
    }
    for (Message& m : batch) {
      auto shared = std::make_shared<const Message>(std::move(m));
      latest[shared->channel] = shared;
      for (auto& [h, c] : clients) {
        const auto sub = c.by_channel.find(shared->channel);
        if (sub != c.by_channel.end()) {
          send_message(h, c, sub->second, *shared);
        }
      }
    }
  }
};

LiveServer::LiveServer(const LiveConfig& config, std::vector<LiveChannelSpec> channels)
    : impl_(std::make_unique<Impl>(config, std::move(channels))) {
  Impl& m = *impl_;
  const std::string where = config.address + ":" + std::to_string(config.port);
  asio::error_code aec;
  const asio::ip::address address = asio::ip::make_address(config.address, aec);
  if (aec) {
    throw std::runtime_error("live view: '" + config.address + "' is not an IP address");
  }
  if (!address.is_loopback() && config.token.empty()) {
    throw std::runtime_error("live view on " + where +
                             ": an address other than loopback needs live.token (docs/live.md)");
  }
  Json info = {{"op", "serverInfo"},
               {"name", config.token.empty() ? "linetrack" : "linetrack (token)"},
               {"capabilities", Json::array()},
               {"sessionId", std::to_string(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                                std::chrono::system_clock::now().time_since_epoch())
                                                .count())}};
  m.server_info = info.dump();
  Json list = Json::array();
  for (std::size_t i = 0; i < m.channels.size(); ++i) {
    list.push_back({{"id", i + 1},
                    {"topic", m.channels[i].topic},
                    {"encoding", "cdr"},
                    {"schemaName", m.channels[i].schema_name},
                    {"schema", m.channels[i].schema},
                    {"schemaEncoding", "ros2msg"}});
  }
  m.advertise = Json({{"op", "advertise"}, {"channels", list}}).dump();

  m.server.clear_access_channels(websocketpp::log::alevel::all);
  m.server.clear_error_channels(websocketpp::log::elevel::all);
  m.server.init_asio();
  m.server.set_reuse_addr(true);
  m.server.set_max_message_size(config.max_request_bytes);
  m.server.set_open_handshake_timeout(5000);
  // The close frame waits behind what the client's buffer holds (up to send_buffer_bytes): a
  // client that reads gets all of it; one that never reads is cut off after this.
  m.server.set_close_handshake_timeout(5000);
  m.server.set_validate_handler([&m](const Hdl& h) {
    auto con = m.server.get_con_from_hdl(h);
    for (const std::string& p : con->get_requested_subprotocols()) {
      if (p == kSubprotocol) {
        con->select_subprotocol(kSubprotocol);
        return true;
      }
    }
    con->set_status(websocketpp::http::status_code::bad_request);
    con->set_body(std::string("this server speaks the subprotocol ") + kSubprotocol + " only\n");
    const std::lock_guard<std::mutex> lock(m.stats_mutex);
    ++m.stats.clients_refused;
    return false;
  });
  m.server.set_open_handler([&m](const Hdl& h) { m.on_open(h); });
  m.server.set_close_handler([&m](const Hdl& h) { m.on_close(h); });
  m.server.set_fail_handler([&m](const Hdl& h) { m.on_close(h); });
  m.server.set_message_handler(
      [&m](const Hdl& h, const Server::message_ptr& msg) { m.on_message(h, msg); });
  websocketpp::lib::error_code ec;
  m.server.listen(asio::ip::tcp::endpoint(address, config.port), ec);
  if (!ec) {
    m.server.start_accept(ec);
  }
  if (ec) {
    throw std::runtime_error("live view: cannot listen on " + where + ": " + ec.message());
  }
  m.port = m.server.get_local_endpoint(aec).port();
  m.thread = std::thread([&m] {
    (void)pthread_setname_np(pthread_self(), "lt-live");
    try {
      m.server.run();
    } catch (const std::exception& e) {
      // The view ends, the run goes on (the recorder's messages are then dropped and counted).
      std::fprintf(stderr, "linetrack: live view stopped: %s\n", e.what());
    }
    m.finished.store(true);
  });
}

LiveServer::~LiveServer() { stop(); }

std::uint16_t LiveServer::port() const noexcept { return impl_->port; }

void LiveServer::publish(std::size_t channel, std::uint64_t time_ns, const std::uint8_t* head,
                         std::size_t head_size, const std::uint8_t* tail, std::size_t tail_size) {
  Impl& m = *impl_;
  if (channel >= m.channels.size()) {
    return;
  }
  {
    const std::lock_guard<std::mutex> lock(m.stats_mutex);
    ++m.stats.published;
  }
  const std::lock_guard<std::mutex> lock(m.queue_mutex);
  if (m.stopped || m.finished.load() || m.queue.size() >= m.config.queue_messages ||
      m.queued_bytes + head_size + tail_size > m.config.queue_bytes) {
    const std::lock_guard<std::mutex> s(m.stats_mutex);
    ++m.stats.queue_dropped;
    return;
  }
  Message msg;
  msg.channel = channel;
  msg.time_ns = time_ns;
  msg.payload.resize(head_size + tail_size);
  if (head_size > 0) {
    std::memcpy(msg.payload.data(), head, head_size);
  }
  if (tail_size > 0) {
    std::memcpy(msg.payload.data() + head_size, tail, tail_size);
  }
  m.queued_bytes += msg.payload.size();
  m.queue.push_back(std::move(msg));
  if (!m.drain_posted) {
    m.drain_posted = true;
    asio::post(m.server.get_io_service(), [&m] { m.drain(); });
  }
}

LiveStats LiveServer::stats() const {
  const std::lock_guard<std::mutex> lock(impl_->stats_mutex);
  return impl_->stats;
}

bool LiveServer::wait_for_subscription(std::chrono::milliseconds patience,
                                       std::chrono::milliseconds settle,
                                       const std::atomic<bool>* stop) const {
  const auto until = std::chrono::steady_clock::now() + patience;
  std::uint64_t seen = 0;
  auto quiet_since = std::chrono::steady_clock::now();
  while (true) {
    const auto now = std::chrono::steady_clock::now();
    const std::uint64_t n = stats().subscriptions;
    if (n != seen) {
      seen = n;
      quiet_since = now;
    } else if (n > 0 && now - quiet_since >= settle) {
      return true;
    }
    if (now >= until || (stop != nullptr && stop->load())) {
      return false;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

void print_live_stats(std::ostream& os, const LiveStats& s) {
  os << "linetrack: live view: " << s.published << " messages published (" << s.queue_dropped
     << " dropped: the server thread behind), " << s.clients_accepted << " clients served, "
     << s.clients_refused << " refused\n";
  for (std::size_t i = 0; i < s.clients.size(); ++i) {
    const LiveClientStats& c = s.clients[i];
    os << "linetrack: live view client " << i + 1 << " (" << c.remote << "): " << c.sent
       << " sent, " << c.dropped << " dropped (its send buffer full), " << c.refused_requests
       << " requests refused\n";
  }
}

void LiveServer::stop() {
  Impl& m = *impl_;
  {
    const std::lock_guard<std::mutex> lock(m.queue_mutex);
    if (m.stopped) {
      return;
    }
    m.stopped = true;
  }
  asio::post(m.server.get_io_service(), [&m] {
    websocketpp::lib::error_code ec;
    m.closing = true;
    m.server.stop_listening(ec);
    for (const auto& entry : m.clients) {
      m.server.close(entry.first, websocketpp::close::status::going_away, "linetrack stops", ec);
    }
  });
  // A client that never reads holds its close handshake until the timeout (5 s).
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(8);
  while (!m.finished.load() && std::chrono::steady_clock::now() < until) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  if (!m.finished.load()) {
    m.server.stop();
  }
  if (m.thread.joinable()) {
    m.thread.join();
  }
}

void parse_live_endpoint(const std::string& text, LiveConfig& config) {
  std::string address = config.address;
  std::string port = text;
  const std::size_t colon = text.rfind(':');
  if (colon != std::string::npos) {
    address = text.substr(0, colon);
    port = text.substr(colon + 1);
    if (address.size() >= 2 && address.front() == '[' && address.back() == ']') {
      address = address.substr(1, address.size() - 2);
    }
  }
  char* end = nullptr;
  const unsigned long p = std::strtoul(port.c_str(), &end, 10);
  if (port.empty() || end == nullptr || *end != '\0' || p > 65535 || address.empty()) {
    throw std::runtime_error("--live '" + text +
                             "': expected PORT or ADDR:PORT (e.g. 8765 or 127.0.0.1:8765)");
  }
  config.address = address;
  config.port = static_cast<std::uint16_t>(p);
}

}  // namespace linetrack::firmware
