#pragma once
/// @file
/// The live view's server: the running loop's streams over the Foxglove WebSocket protocol
/// (subprotocol `foxglove.websocket.v1`; docs/live.md), so that Foxglove or Lichtblick shows a
/// running cell as it shows a recording.
///
/// It runs in its own ordinary thread (`lt-live`) with its own event loop; nothing of it is on
/// the RT path. The recorder thread, which drains the loop's lock-free rings and encodes the
/// messages, hands each encoded message to publish(): a bounded queue, never a wait. The server
/// thread sends each message to every client subscribed to its channel unless that client's
/// send buffer is over its limit: then the message is dropped for that client and counted. The
/// newest message of every channel is kept, so that a client subscribing late gets the current
/// state at once.
///
/// Protocol: serverInfo and advertise on connect; subscribe / unsubscribe; message data (binary:
/// 0x01, u32 subscription id, u64 time in ns, the CDR payload); status (0 info, 1 warning,
/// 2 error) for every request refused or ignored. The client must offer the subprotocol (the
/// handshake is refused otherwise). With a token configured the client presents it in the URL's
/// query (`ws://host:port/?token=...`); a client without it gets an error status and is closed.
/// Beyond max_clients a client gets an error status and is closed (1013, try again later).
///
/// This header and its implementation are C++17 (Debian's websocketpp 0.8.2 does not compile as
/// C++20): no project headers are included here.

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <ostream>
#include <string>
#include <vector>

namespace linetrack::firmware {

struct LiveConfig {
  std::string address = "127.0.0.1";
  std::uint16_t port = 0;  ///< 0: a free port chosen by the system (port() tells)
  /// Required of every client when not empty (always, when the address is not loopback).
  std::string token;
  std::size_t max_clients = 4;
  /// Per client: bytes queued for sending beyond which messages are dropped for it.
  std::size_t send_buffer_bytes = 4U << 20U;
  /// Messages (and their bytes) between publish() and the server thread beyond which
  /// publish() drops.
  std::size_t queue_messages = 4096;
  std::size_t queue_bytes = 64U << 20U;
  /// Largest message a client may send (a larger one closes its connection: 1009).
  std::size_t max_request_bytes = 64U << 10U;
};

struct LiveChannelSpec {
  std::string topic;
  std::string schema_name;
  std::string schema;  ///< ros2msg text; the encoding is cdr
};

struct LiveClientStats {
  std::string remote;
  std::uint64_t sent = 0;     ///< message data frames sent
  std::uint64_t dropped = 0;  ///< message data frames dropped: its send buffer was over the limit
  std::uint64_t refused_requests = 0;  ///< requests answered with a warning or error status
  bool open = false;
};

struct LiveStats {
  std::uint64_t published = 0;      ///< messages handed to publish()
  std::uint64_t queue_dropped = 0;  ///< dropped by publish(): the server thread was behind
  std::uint64_t clients_accepted = 0;
  std::uint64_t clients_refused = 0;     ///< too many, without the token, or no subprotocol
  std::uint64_t subscriptions = 0;       ///< subscriptions accepted, all clients
  std::vector<LiveClientStats> clients;  ///< every client served, in connection order
};

class LiveServer {
 public:
  /// Listens on config.address:config.port and starts the server thread. Throws
  /// std::runtime_error naming the address and port when it cannot listen, or when the address
  /// is not loopback and no token is configured.
  LiveServer(const LiveConfig& config, std::vector<LiveChannelSpec> channels);
  ~LiveServer();
  LiveServer(const LiveServer&) = delete;
  LiveServer& operator=(const LiveServer&) = delete;

  /// The port listened on.
  [[nodiscard]] std::uint16_t port() const noexcept;
  /// Any one thread (the recorder's): a message of channel @p channel (index into the specs) at
  /// @p time_ns, its payload the concatenation of @p head and @p tail. Copies; never waits for
  /// a client.
  void publish(std::size_t channel, std::uint64_t time_ns, const std::uint8_t* head,
               std::size_t head_size, const std::uint8_t* tail = nullptr,
               std::size_t tail_size = 0);
  [[nodiscard]] LiveStats stats() const;
  /// Blocks until some client has subscribed to a channel and then subscribed to nothing more
  /// for @p settle (a client subscribes channel by channel), at most @p patience; false: none,
  /// or @p stop was set.
  bool wait_for_subscription(std::chrono::milliseconds patience, std::chrono::milliseconds settle,
                             const std::atomic<bool>* stop) const;
  /// Closes every connection (1001, going away) and joins the thread. Idempotent.
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The statistics, a line per client, as `run` prints them at its end.
void print_live_stats(std::ostream& os, const LiveStats& s);

/// "PORT" or "ADDR:PORT" (the --live argument) into @p config; throws std::runtime_error that
/// names the argument.
void parse_live_endpoint(const std::string& text, LiveConfig& config);

}  // namespace linetrack::firmware
