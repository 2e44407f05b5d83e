// The policy server's message logic (MessageRouter) without a network: requests built with
// msgpack-cxx's packer the way Python's msgpack_numpy writes them, replies decoded and checked
// field by field; plus the server's bind errors. The websocket side is tested from Python
// (check_policy_server.py) with a client written like the authors'.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <new>
#include <optional>
#include <string>
#include <vector>

#include "runtime/error.h"
#include "runtime/serve/message_router.h"
#include "runtime/serve/msgpack_codec.h"
#include "runtime/serve/policy_server.h"
#include "tests/serve/fake_policy.h"

// Live heap blocks through the global operator new, to show that requests leave nothing behind.
namespace {
std::atomic<long> g_live_blocks{0};
std::atomic<long> g_allocations{0};
}  // namespace

void* operator new(std::size_t size) {
  void* block = std::malloc(size == 0 ? 1 : size);
  if (block == nullptr) throw std::bad_alloc();
  ++g_live_blocks;
  ++g_allocations;
  return block;
}
void* operator new[](std::size_t size) { return operator new(size); }
void operator delete(void* block) noexcept {
  if (block == nullptr) return;
  --g_live_blocks;
  std::free(block);
}
void operator delete[](void* block) noexcept { operator delete(block); }
void operator delete(void* block, std::size_t) noexcept { operator delete(block); }
void operator delete[](void* block, std::size_t) noexcept { operator delete(block); }

namespace loopvla::serve {
namespace {

constexpr int kHeight = 4;
constexpr int kWidth = 5;

struct Image {
  std::vector<std::uint8_t> pixels;
  std::vector<std::int64_t> shape{kHeight, kWidth, 3};
  std::string dtype = "|u1";
};

Image make_image(int seed, int height = kHeight, int width = kWidth) {
  Image image;
  image.shape = {height, width, 3};
  image.pixels.resize(static_cast<std::size_t>(height * width * 3));
  for (std::size_t i = 0; i < image.pixels.size(); ++i) image.pixels[i] = static_cast<std::uint8_t>((i * 37 + seed * 11) % 256);
  return image;
}

void pack_key(Packer& packer, std::string_view key, bool bin) {
  if (bin) {
    packer.pack_bin(static_cast<std::uint32_t>(key.size()));
    packer.pack_bin_body(key.data(), static_cast<std::uint32_t>(key.size()));
  } else {
    pack_str(packer, key);
  }
}

// As msgpack_numpy.pack_array: bin keys (or str keys, which its readers accept too).
void pack_image(Packer& packer, const Image& image, bool bin_keys = true) {
  packer.pack_map(4);
  pack_key(packer, "__ndarray__", bin_keys);
  packer.pack_true();
  pack_key(packer, "data", bin_keys);
  packer.pack_bin(static_cast<std::uint32_t>(image.pixels.size()));
  packer.pack_bin_body(reinterpret_cast<const char*>(image.pixels.data()), static_cast<std::uint32_t>(image.pixels.size()));
  pack_key(packer, "dtype", bin_keys);
  pack_str(packer, image.dtype);
  pack_key(packer, "shape", bin_keys);
  packer.pack_array(static_cast<std::uint32_t>(image.shape.size()));
  for (std::int64_t extent : image.shape) packer.pack_int64(extent);
}

std::string packed(const std::function<void(Packer&)>& write) {
  msgpack::sbuffer buffer;
  Packer packer(buffer);
  write(packer);
  return std::string(buffer.data(), buffer.size());
}

struct Example {
  std::vector<Image> images;
  std::string lang;
};

// {"examples": [{"image": [...], "lang": ...}, ...], "request_id"?, "type"?} (str keys, as a
// Python client's own dict keys are).
std::string infer_message(const std::vector<Example>& examples, std::optional<std::string> request_id = std::nullopt,
                          std::optional<std::string> type = std::nullopt, bool bin_keys = false) {
  return packed([&](Packer& packer) {
    packer.pack_map(1 + (request_id ? 1 : 0) + (type ? 1 : 0));
    if (type) {
      pack_key(packer, "type", bin_keys);
      pack_str(packer, *type);
    }
    if (request_id) {
      pack_key(packer, "request_id", bin_keys);
      pack_str(packer, *request_id);
    }
    pack_key(packer, "examples", bin_keys);
    packer.pack_array(static_cast<std::uint32_t>(examples.size()));
    for (const Example& example : examples) {
      packer.pack_map(2);
      pack_key(packer, "image", bin_keys);
      packer.pack_array(static_cast<std::uint32_t>(example.images.size()));
      for (const Image& image : example.images) pack_image(packer, image, bin_keys);
      pack_key(packer, "lang", bin_keys);
      pack_str(packer, example.lang);
    }
  });
}

Example two_view_example(int seed, std::string lang) { return {{make_image(seed), make_image(seed + 1)}, std::move(lang)}; }

// A decoded reply; the handle keeps the objects alive.
struct Reply {
  msgpack::object_handle handle;
  const msgpack::object& root() const { return handle.get(); }
  std::string text(std::string_view key) const {
    const msgpack::object* value = find_key(root(), key);
    if (value == nullptr || !as_bytes(*value)) return "<absent>";
    return std::string(*as_bytes(*value));
  }
  bool ok() const {
    const msgpack::object* value = find_key(root(), "ok");
    return value != nullptr && value->type == msgpack::type::BOOLEAN && value->via.boolean;
  }
  std::string error_message() const {
    const msgpack::object* error = find_key(root(), "error");
    if (error == nullptr) return "<no error>";
    const msgpack::object* message = find_key(*error, "message");
    return message && as_bytes(*message) ? std::string(*as_bytes(*message)) : "<no message>";
  }
  const msgpack::object& data(std::string_view key) const {
    const msgpack::object* data = find_key(root(), "data");
    if (data == nullptr || find_key(*data, key) == nullptr) throw std::runtime_error("reply has no data." + std::string(key));
    return *find_key(*data, key);
  }
};

Reply decode(std::span<const char> bytes) { return Reply{msgpack::unpack(bytes.data(), bytes.size())}; }

class ServeRouterTest : public ::testing::Test {
 protected:
  test::FakePolicy policy;
  InferHandler handler = std::ref(policy);
  MessageRouter router{ServeSpec{2, kHeight, kWidth}, handler};

  Reply route(const std::string& message) { return decode(router.route({message.data(), message.size()})); }
  void expect_error(const std::string& message, const std::string& expected_substring, const char* type = "inference_result") {
    Reply reply = route(message);
    EXPECT_EQ(reply.text("status"), "error");
    EXPECT_FALSE(reply.ok());
    EXPECT_EQ(reply.text("type"), type);
    EXPECT_NE(reply.error_message().find(expected_substring), std::string::npos)
        << "message: " << reply.error_message() << "\nexpected to contain: " << expected_substring;
    EXPECT_TRUE(router.last_reply_is_error());
    // The router keeps serving: the next good request is answered normally.
    Reply good = route(infer_message({two_view_example(1, "pick")}));
    EXPECT_TRUE(good.ok()) << good.error_message();
  }
};

std::uint64_t byte_sum(const std::vector<std::uint8_t>& bytes) {
  std::uint64_t sum = 0;
  for (std::uint8_t b : bytes) sum += b;
  return sum;
}

TEST_F(ServeRouterTest, PingEchoesRequestId) {
  Reply reply = route(packed([](Packer& p) {
    p.pack_map(2);
    pack_str(p, "type");
    pack_str(p, "ping");
    pack_str(p, "request_id");
    p.pack_int64(42);
  }));
  EXPECT_EQ(reply.text("status"), "ok");
  EXPECT_TRUE(reply.ok());
  EXPECT_EQ(reply.text("type"), "ping");
  const msgpack::object* id = find_key(reply.root(), "request_id");
  ASSERT_NE(id, nullptr);
  ASSERT_EQ(id->type, msgpack::type::POSITIVE_INTEGER);
  EXPECT_EQ(id->via.u64, 42u);
  EXPECT_FALSE(router.last_reply_is_error());
}

TEST_F(ServeRouterTest, InferReplyHoldsExactActionsAndExtras) {
  Example first = two_view_example(3, "put the bowl on the plate");
  Example second = two_view_example(8, "open the drawer");
  Reply reply = route(infer_message({first, second}, "req-7"));
  ASSERT_TRUE(reply.ok()) << reply.error_message();
  EXPECT_EQ(reply.text("type"), "inference_result");
  EXPECT_EQ(reply.text("request_id"), "req-7");

  NdArrayView actions = read_ndarray(reply.data("normalized_actions"));
  EXPECT_EQ(actions.dtype, "<f4");
  ASSERT_EQ(actions.rank, 3);
  EXPECT_EQ(actions.shape[0], 2);
  EXPECT_EQ(actions.shape[1], 8);
  EXPECT_EQ(actions.shape[2], 7);
  // The array sits unaligned inside the reply: copy it out.
  std::vector<float> values(actions.data.size() / sizeof(float));
  std::memcpy(values.data(), actions.data.data(), values.size() * sizeof(float));
  const Example* examples[] = {&first, &second};
  for (int b = 0; b < 2; ++b) {
    std::uint64_t lang_sum = 0;
    for (unsigned char c : examples[b]->lang) lang_sum += c;
    for (int t = 0; t < 8; ++t) {
      for (int j = 0; j < 7; ++j) {
        float expected = test::fake_action(byte_sum(examples[b]->images[0].pixels), byte_sum(examples[b]->images[1].pixels), lang_sum, t, j);
        EXPECT_EQ(values[(b * 8 + t) * 7 + j], expected) << "b " << b << " t " << t << " j " << j;
      }
    }
  }
  const msgpack::object& forward_time = reply.data("forward_time");
  ASSERT_EQ(forward_time.type, msgpack::type::FLOAT64);
  EXPECT_GE(forward_time.via.f64, 0.0);
  EXPECT_LT(forward_time.via.f64, 10.0);
  NdArrayView iterations = read_ndarray(reply.data("iterations_run"));
  EXPECT_EQ(iterations.dtype, "<i4");
  ASSERT_EQ(iterations.rank, 1);
  EXPECT_EQ(iterations.shape[0], 2);
  NdArrayView halting = read_ndarray(reply.data("halting_p"));
  EXPECT_EQ(halting.shape[1], 3);
}

TEST_F(ServeRouterTest, AbsentRequestIdIsDefaultAndTypeDefaultsToInfer) {
  Reply reply = route(infer_message({two_view_example(0, "x")}));
  ASSERT_TRUE(reply.ok()) << reply.error_message();
  EXPECT_EQ(reply.text("type"), "inference_result");
  EXPECT_EQ(reply.text("request_id"), "default");  // the authors' server: msg.get("request_id", "default")
  EXPECT_TRUE(route(infer_message({two_view_example(0, "x")}, std::nullopt, "predict_action")).ok());
}

TEST_F(ServeRouterTest, BinKeysAreReadLikeStrKeys) {
  Reply str_keys = route(infer_message({two_view_example(5, "stack")}, "a", "infer", false));
  Reply bin_keys = route(infer_message({two_view_example(5, "stack")}, "a", "infer", true));
  ASSERT_TRUE(str_keys.ok()) << str_keys.error_message();
  ASSERT_TRUE(bin_keys.ok()) << bin_keys.error_message();
  NdArrayView a = read_ndarray(str_keys.data("normalized_actions"));
  NdArrayView b = read_ndarray(bin_keys.data("normalized_actions"));
  ASSERT_EQ(a.data.size(), b.data.size());
  EXPECT_TRUE(std::equal(a.data.begin(), a.data.end(), b.data.begin()));
}

TEST_F(ServeRouterTest, RepliesEncodeNdarraysWithBinKeysLikeMsgpackNumpy) {
  Reply reply = route(infer_message({two_view_example(2, "y")}));
  const msgpack::object& actions = reply.data("normalized_actions");
  ASSERT_EQ(actions.type, msgpack::type::MAP);
  for (std::uint32_t i = 0; i < actions.via.map.size; ++i) {
    EXPECT_EQ(actions.via.map.ptr[i].key.type, msgpack::type::BIN) << "key " << i;
  }
}

TEST_F(ServeRouterTest, MalformedMessagesGetNamedErrors) {
  expect_error("\xc1", "message is not msgpack");
  expect_error(std::string("\x92\x01", 2), "message is not msgpack");  // array of 2 with one element
  expect_error(packed([](Packer& p) { p.pack_array(0); }), "message is a msgpack array, not a map");
  expect_error(packed([](Packer& p) { p.pack_map(0); }) + "x", "bytes follow the first msgpack object");
  expect_error(packed([](Packer& p) { p.pack_map(0); }), "message has no 'examples'");
  expect_error(packed([](Packer& p) {
                 p.pack_map(1);
                 pack_str(p, "examples");
                 p.pack_map(0);
               }),
               "'examples' is a map, not a list");
  expect_error(infer_message({}), "'examples' is empty");
  expect_error(packed([](Packer& p) {
                 p.pack_map(1);
                 pack_str(p, "examples");
                 p.pack_array(1);
                 p.pack_int64(3);
               }),
               "examples[0] is a positive integer, not a map");
  expect_error(packed([](Packer& p) {
                 p.pack_map(1);
                 pack_str(p, "examples");
                 p.pack_array(1);
                 p.pack_map(1);
                 pack_str(p, "lang");
                 pack_str(p, "hi");
               }),
               "examples[0] has no 'image'");
  expect_error(packed([](Packer& p) {
                 p.pack_map(1);
                 pack_str(p, "examples");
                 p.pack_array(1);
                 p.pack_map(1);
                 pack_str(p, "image");
                 p.pack_array(0);
               }),
               "examples[0] has no 'lang'");
  expect_error(packed([](Packer& p) {
                 p.pack_map(2);
                 pack_str(p, "type");
                 pack_str(p, "reset");
                 pack_str(p, "request_id");
                 pack_str(p, "r1");
               }),
               "Unsupported message type 'reset'", "unknown");
  expect_error(packed([](Packer& p) {
                 p.pack_map(1);
                 pack_str(p, "type");
                 p.pack_int64(1);
               }),
               "'type' is a positive integer, not a string", "unknown");
}

TEST_F(ServeRouterTest, BadImagesGetNamedErrors) {
  Example one_view{{make_image(0)}, "a"};
  expect_error(infer_message({one_view}), "examples[0].image has 1 images, the policy needs 2");
  Example floats = two_view_example(0, "a");
  floats.images[1].dtype = "<f4";
  floats.images[1].shape = {kHeight, kWidth, 3};
  floats.images[1].pixels.resize(kHeight * kWidth * 3 * 4);
  expect_error(infer_message({floats}), "examples[0].image[1] has dtype '<f4', the policy needs uint8");
  Example gray = two_view_example(0, "a");
  gray.images[0].shape = {kHeight, kWidth * 3};
  expect_error(infer_message({gray}), "examples[0].image[0] has shape [4,15], the policy needs H x W x 3");
  Example big = {{make_image(0, 6, 5), make_image(1)}, "a"};
  expect_error(infer_message({big}), "examples[0].image[0] is 6x5 (HxW), the policy needs 4x5");
  Example short_data = two_view_example(0, "a");
  short_data.images[1].pixels.pop_back();
  expect_error(infer_message({short_data}), "examples[0].image[1]: ndarray data has 59 bytes, but dtype '|u1' and shape [4,5,3] need 60");
  Example bad_dtype = two_view_example(0, "a");
  bad_dtype.images[0].dtype = "<x9";
  expect_error(infer_message({bad_dtype}), "examples[0].image[0]: ndarray dtype '<x9' is not a supported numpy dtype");
  Example negative = two_view_example(0, "a");
  negative.images[0].shape = {-4, kWidth, 3};
  expect_error(infer_message({negative}), "examples[0].image[0]: ndarray shape[0] is a negative integer");
  expect_error(packed([](Packer& p) {
                 p.pack_map(1);
                 pack_str(p, "examples");
                 p.pack_array(1);
                 p.pack_map(2);
                 pack_str(p, "image");
                 p.pack_array(2);
                 pack_str(p, "not an image");
                 pack_image(p, make_image(0));
                 pack_str(p, "lang");
                 pack_str(p, "a");
               }),
               "examples[0].image[0] is a str, not an ndarray");
  expect_error(packed([](Packer& p) {
                 p.pack_map(1);
                 pack_str(p, "examples");
                 p.pack_array(1);
                 p.pack_map(2);
                 pack_str(p, "image");
                 pack_image(p, make_image(0));
                 pack_str(p, "lang");
                 pack_str(p, "a");
               }),
               "examples[0].image is a ndarray, not a list of images");
  expect_error(packed([](Packer& p) {
                 p.pack_map(1);
                 pack_str(p, "examples");
                 p.pack_array(1);
                 p.pack_map(2);
                 pack_str(p, "image");
                 p.pack_array(2);
                 pack_image(p, make_image(0));
                 p.pack_map(1);
                 pack_key(p, "__ndarray__", true);
                 p.pack_true();
                 pack_str(p, "lang");
                 p.pack_int64(5);
               }),
               "examples[0].lang is a positive integer, not a string");
}

TEST_F(ServeRouterTest, HugeDeclaredContainerIsRefusedWithoutReserving) {
  // A map header claiming 2^32 - 1 entries in a five-byte message.
  expect_error(std::string("\xdf\xff\xff\xff\xff", 5), "message is not msgpack");
}

TEST_F(ServeRouterTest, HandlerExceptionBecomesErrorReply) {
  expect_error(infer_message({two_view_example(0, "raise")}, "r9"), "fake policy refuses the instruction 'raise'");
  Reply reply = route(infer_message({two_view_example(0, "raise")}, "r9"));
  EXPECT_EQ(reply.text("request_id"), "r9");
}

TEST(ServeRouter, InconsistentHandlerResultIsAnErrorReply) {
  InferHandler handler = [](std::span<const ServeExample>, ServeResult& result) {
    result.normalized_actions.assign(55, 0.0f);
    result.actions_shape = {1, 8, 7};
  };
  MessageRouter router(ServeSpec{2, 0, 0}, handler);
  std::string message = infer_message({two_view_example(0, "a")});
  Reply reply = decode(router.route({message.data(), message.size()}));
  EXPECT_FALSE(reply.ok());
  EXPECT_NE(reply.error_message().find("55 normalized_actions with actions_shape [1,8,7]"), std::string::npos)
      << reply.error_message();
}

TEST(ServeRouter, AnySizeAcceptedWhenTheSpecSaysZero) {
  test::FakePolicy policy;
  InferHandler handler = std::ref(policy);
  MessageRouter router(ServeSpec{2, 0, 0}, handler);
  std::string message = infer_message({{{make_image(0, 7, 9), make_image(1, 2, 3)}, "a"}});
  EXPECT_TRUE(decode(router.route({message.data(), message.size()})).ok());
}

TEST_F(ServeRouterTest, RepeatedRequestsAreIdenticalAndLeaveNoHeapBehind) {
  std::string message = infer_message({two_view_example(4, "wipe the table"), two_view_example(6, "close")}, "same");
  auto strip_time = [](Reply reply) {
    NdArrayView actions = read_ndarray(reply.data("normalized_actions"));
    return std::vector<std::uint8_t>(actions.data.begin(), actions.data.end());
  };
  std::vector<std::uint8_t> first = strip_time(route(message));
  for (int i = 0; i < 20; ++i) router.route({message.data(), message.size()});  // warm the buffers
  long probe = g_allocations.load();
  delete new int(1);
  ASSERT_EQ(g_allocations.load() - probe, 1) << "the counting operator new is not in use";
  long live_before = g_live_blocks.load();
  long allocations_before = g_allocations.load();
  for (int i = 0; i < 200; ++i) {
    std::span<const char> reply = router.route({message.data(), message.size()});
    ASSERT_FALSE(router.last_reply_is_error());
    ASSERT_GT(reply.size(), 0u);
  }
  long live_after = g_live_blocks.load();
  EXPECT_EQ(live_after, live_before) << "requests left heap blocks behind";
  // msgpack's parser allocates its small container stack per message (and frees it); nothing else.
  EXPECT_LE(g_allocations.load() - allocations_before, 200 * 2);
  EXPECT_EQ(strip_time(route(message)), first);
}

TEST(ServeMetadata, PackedAsAMsgpackMap) {
  std::string bytes = pack_metadata({{"env", "libero"}, {"views", 2}, {"ratio", 0.5}, {"names", {"primary", "wrist"}}});
  msgpack::object_handle handle = msgpack::unpack(bytes.data(), bytes.size());
  const msgpack::object& root = handle.get();
  ASSERT_EQ(root.type, msgpack::type::MAP);
  EXPECT_EQ(*as_bytes(*find_key(root, "env")), "libero");
  EXPECT_EQ(find_key(root, "views")->via.u64, 2u);
  EXPECT_DOUBLE_EQ(find_key(root, "ratio")->via.f64, 0.5);
  EXPECT_EQ(find_key(root, "names")->via.array.size, 2u);
  EXPECT_THROW(pack_metadata(nlohmann::json::array()), InputError);
}

TEST(ServePolicyServer, BindsAFreePortAndRefusesATakenOne) {
  InferHandler handler = [](std::span<const ServeExample>, ServeResult&) {};
  ServeOptions options;
  options.host = "127.0.0.1";
  options.port = 0;
  options.stop_on_signals = false;
  options.log = [](std::string_view) {};
  PolicyServer first(options, ServeSpec{}, handler);
  ASSERT_GT(first.port(), 0);
  options.port = first.port();
  try {
    PolicyServer second(options, ServeSpec{}, handler);
    FAIL() << "a second server bound the same port";
  } catch (const InputError& error) {
    EXPECT_NE(std::string(error.what()).find("cannot listen on 127.0.0.1:" + std::to_string(first.port())), std::string::npos)
        << error.what();
  }
  first.stop();
  first.run();  // stopped before it ran: returns at once
}

TEST(ServePolicyServer, BadHostAndSpecAreNamed) {
  InferHandler handler = [](std::span<const ServeExample>, ServeResult&) {};
  ServeOptions options;
  options.host = "300.1.2.3";
  options.port = 0;
  EXPECT_THROW(PolicyServer(options, ServeSpec{}, handler), InputError);
  options.host = "127.0.0.1";
  EXPECT_THROW(PolicyServer(options, ServeSpec{0, 0, 0}, handler), InputError);
  EXPECT_THROW(PolicyServer(options, ServeSpec{}, InferHandler()), InputError);
}

}  // namespace
}  // namespace loopvla::serve
