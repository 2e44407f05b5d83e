// PyTorch .pt checkpoints: real torch 1.13 files, a torch-2.x layout, and one broken file per
// rule (tests/data/torch-pt/make_fixtures.py made them all). Values are compared bit for bit
// with the literals the script wrote, not through loopvla's own dtype conversions.
#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

#include "importer/checkpoint.h"
#include "importer/tensor_store.h"
#include "importer/torch_pickle.h"
#include "importer/zip_archive.h"
#include "runtime/error.h"
#include "runtime/io/safetensors_writer.h"
#include "tests/test_util.h"

namespace loopvla {
namespace {

std::string fixture(const std::string& name) { return test::data_path("torch-pt/" + name); }

template <typename T>
std::vector<T> values_of(const TensorRef& ref) {
  const auto bytes = ref.bytes();
  std::vector<T> out(bytes.size() / sizeof(T));
  std::memcpy(out.data(), bytes.data(), out.size() * sizeof(T));
  return out;
}

std::vector<uint32_t> f32_bits(const std::vector<float>& values) {
  std::vector<uint32_t> bits(values.size());
  std::memcpy(bits.data(), values.data(), values.size() * sizeof(float));
  return bits;
}

const TensorRef& tensor(const TensorStore& store, const std::string& name) {
  const TensorRef* ref = store.find(name);
  if (ref == nullptr) throw std::logic_error("no tensor " + name);
  return *ref;
}

TEST(TorchArchive, ReadsF32F16Bf16AndScalarsBitExact) {
  const TensorStore store = TensorStore::open_torch_archive(fixture("dtypes.pt"));
  ASSERT_EQ(store.tensors().size(), 4u);
  const TensorRef& f32 = tensor(store, "w_f32");
  EXPECT_EQ(f32.info->dtype, DType::kF32);
  EXPECT_EQ(f32.info->shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(values_of<uint32_t>(f32), f32_bits({0.1f, -2.5f, 3.0e-3f, 1.0e30f, -0.0f, 7.0f}));
  const TensorRef& f16 = tensor(store, "w_f16");
  EXPECT_EQ(f16.info->dtype, DType::kF16);
  EXPECT_EQ(values_of<uint16_t>(f16), (std::vector<uint16_t>{0x3C00, 0xC000, 0x3800, 0x7BFF, 0x0001, 0x8000}));
  const TensorRef& bf16 = tensor(store, "w_bf16");
  EXPECT_EQ(bf16.info->dtype, DType::kBF16);
  EXPECT_EQ(bf16.info->shape, (std::vector<int64_t>{2, 2}));
  EXPECT_EQ(values_of<uint16_t>(bf16), (std::vector<uint16_t>{0x3F80, 0xC000, 0x4049, 0x0001}));
  const TensorRef& scale = tensor(store, "scale");
  EXPECT_TRUE(scale.info->shape.empty());
  EXPECT_EQ(values_of<float>(scale), std::vector<float>{0.25f});
  // PyTorch aligns every record to 64 bytes; the views keep that alignment.
  const auto* base = f32.file->mapping().bytes().data();
  EXPECT_EQ((f32.bytes().data() - base) % 64, 0);
  EXPECT_EQ(f32.file->path(), fixture("dtypes.pt"));
  EXPECT_NO_THROW(check_tensor_values(store));
}

// embed, lm_head (the same tensor object, memoized in the pickle) and an alias view (another
// tensor on the same storage) share bytes; the clone has its own equal bytes.
void expect_tied_state(const TensorStore& store) {
  ASSERT_EQ(store.tensors().size(), 4u);
  const TensorRef& embed = tensor(store, "model.embed_tokens.weight");
  std::vector<float> expected(12);
  for (size_t i = 0; i < expected.size(); ++i) expected[i] = 0.5f * static_cast<float>(i);
  EXPECT_EQ(values_of<float>(embed), expected);
  EXPECT_EQ(tensor(store, "lm_head.weight").bytes().data(), embed.bytes().data());
  EXPECT_EQ(tensor(store, "lm_head_alias.weight").bytes().data(), embed.bytes().data());
  const TensorRef& copy = tensor(store, "lm_head_copy.weight");
  EXPECT_NE(copy.bytes().data(), embed.bytes().data());
  EXPECT_EQ(values_of<float>(copy), expected);
  EXPECT_EQ(copy.info->shape, (std::vector<int64_t>{4, 3}));
}

TEST(TorchArchive, SharedStoragesAndSeparateCopies) {
  expect_tied_state(TensorStore::open_torch_archive(fixture("tied.pt")));  // torch 1.13, folder "archive"
}

TEST(TorchArchive, Torch2LayoutWithStemFolderByteorderAndSerializationId) {
  const TorchArchive archive(fixture("steps_7_pytorch_model.pt"));
  EXPECT_EQ(archive.contents().prefix, "steps_7_pytorch_model");
  expect_tied_state(open_checkpoint_file(fixture("steps_7_pytorch_model.pt")));
}

TEST(TorchArchive, Zip64ExtraFieldsInEveryEntry) {
  const TensorStore store = TensorStore::open_torch_archive(fixture("zip64_forced.pt"));
  EXPECT_EQ(values_of<uint16_t>(tensor(store, "b")), (std::vector<uint16_t>{0x3F80, 0xC000, 0x4049, 0x0001}));
}

TEST(TorchArchive, NonZeroStorageOffsets) {
  const TensorStore store = TensorStore::open_torch_archive(fixture("offset.pt"));
  const TensorRef& head = tensor(store, "head");  // base[:1], base = arange(12) - 5 as [4, 3]
  const TensorRef& tail = tensor(store, "tail");  // base[1:], offset 3
  const TensorRef& row = tensor(store, "row");    // base[3], offset 9
  EXPECT_EQ(values_of<float>(head), (std::vector<float>{-5, -4, -3}));
  EXPECT_EQ(values_of<float>(tail), (std::vector<float>{-2, -1, 0, 1, 2, 3, 4, 5, 6}));
  EXPECT_EQ(values_of<float>(row), (std::vector<float>{4, 5, 6}));
  EXPECT_EQ(tail.bytes().data(), head.bytes().data() + 3 * sizeof(float));
  EXPECT_EQ(row.bytes().data(), head.bytes().data() + 9 * sizeof(float));
}

TEST(TorchArchive, NestedStateDictIsUnwrappedWithANote) {
  const TensorStore store = TensorStore::open_torch_archive(fixture("wrapped.pt"));
  EXPECT_EQ(values_of<float>(tensor(store, "a")), (std::vector<float>{1, 1}));
  ASSERT_EQ(store.notes().size(), 1u);
  EXPECT_NE(store.notes()[0].find("'state_dict' entry"), std::string::npos);
}

TEST(TorchArchive, ParametersAreTheirTensors) {
  const TensorStore store = TensorStore::open_torch_archive(fixture("parameter.pt"));
  EXPECT_EQ(values_of<float>(tensor(store, "p")), (std::vector<float>{2, 2, 2}));
}

// The writer copies retained tensors straight from the source mapping (copy_file_range at the
// tensor's offset): the same path must work for .pt views.
TEST(TorchArchive, WriterCopiesTensorsFromTheArchiveMapping) {
  const TensorStore store = TensorStore::open_torch_archive(fixture("offset.pt"));
  const TensorRef& tail = tensor(store, "tail");
  test::ScratchDir dir;
  write_safetensors(dir.file("out.safetensors"),
                    {tensor_from_file("tail", tail.info->dtype, tail.info->shape, tail.file->mapping(), tail.bytes())});
  const TensorStore out = open_checkpoint_file(dir.file("out.safetensors"));
  EXPECT_EQ(values_of<float>(tensor(out, "tail")), values_of<float>(tail));
}

TEST(TorchArchive, CheckpointFileDispatchBySuffix) {
  EXPECT_EQ(open_checkpoint_file(fixture("dtypes.pt")).tensors().size(), 4u);
  EXPECT_GT(open_checkpoint_file(test::data_path("hf-tiny/qwen3/model.safetensors")).tensors().size(), 0u);
  try {
    open_checkpoint_file(fixture("dtypes.bin"));
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("unknown checkpoint suffix '.bin'"), std::string::npos) << e.what();
  }
}

std::string error_opening(const std::string& path) {
  try {
    TensorStore::open_torch_archive(path);
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

std::string error_parsing(const std::vector<uint8_t>& image) {
  try {
    parse_torch_archive(std::as_bytes(std::span(image)), "image.pt");
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

struct BadFile {
  const char* file;
  const char* expected;  // substring of the message
};

TEST(TorchArchive, NamedErrorsForBadFiles) {
  const BadFile cases[] = {
      {"legacy.pt", "legacy PyTorch format (torch.save before torch 1.6, or with _use_new_zipfile_serialization=False)"},
      {"compressed.pt", "zip entry 'dtypes/data.pkl' is compressed (method 8)"},
      {"forbidden_global.pt", "global 'os.system' is not allowed"},
      {"missing_storage.pt", "tensor 'w': its storage record 'missing_storage/data/0' is missing"},
      {"tensor_too_large.pt", "tensor 'w': needs elements [2, +6) but its storage '0' holds 6"},
      {"storage_size_mismatch.pt", "holds 20 bytes but its persistent id declares 6 F32 elements"},
      {"bad_strides.pt", "tensor 'w': is not contiguous: stride 2 of dimension 1 should be 1"},
      {"noncontiguous.pt", "tensor 't': is not contiguous"},
      {"int64.pt", "tensor 'ids': dtype int64 (torch.LongStorage) is not supported"},
      {"nested_value.pt", "entry 'step' is an int, not a tensor"},
      {"big_endian.pt", "says 'big': only little-endian checkpoints are read"},
      {"overlap.pt", "zip entries 'overlap/version' and 'overlap/data.pkl' overlap"},
      {"duplicate.pt", "zip entry 'duplicate/version' appears twice"},
      {"traversal.pt", "zip entry name 'traversal/../../etc/passwd' has an empty, '.' or '..' path part"},
  };
  for (const BadFile& c : cases) {
    const std::string message = error_opening(fixture(c.file));
    EXPECT_NE(message.find(c.expected), std::string::npos) << c.file << ": " << message;
    EXPECT_EQ(message.rfind(fixture(c.file), 0), 0u) << c.file << " is not named first: " << message;
  }
}

TEST(TorchArchive, NamedErrorsForTruncatedDamagedAndForeignFiles) {
  const std::vector<uint8_t> good = test::read_bytes(fixture("dtypes.pt"));
  EXPECT_NE(error_parsing({good.begin(), good.end() - 30}).find("no end-of-central-directory record"), std::string::npos);
  EXPECT_NE(error_parsing({good.begin(), good.begin() + 700}).find("truncated"), std::string::npos);
  const std::string text = "hello, not a checkpoint";
  EXPECT_NE(error_parsing({text.begin(), text.end()}).find("not a zip archive"), std::string::npos);
  EXPECT_NE(error_parsing({}).find("not a zip archive"), std::string::npos);

  const ZipDirectory dir = parse_zip(std::as_bytes(std::span(good)), "dtypes.pt");
  const ZipEntry* pickle = dir.find("dtypes/data.pkl");
  ASSERT_NE(pickle, nullptr);
  std::vector<uint8_t> damaged = good;
  damaged[pickle->data_offset + 10] ^= 0x20;
  EXPECT_NE(error_parsing(damaged).find("record 'dtypes/data.pkl' fails its CRC check"), std::string::npos);
}

std::string pickle_error(const std::string& bytes) {
  try {
    parse_torch_pickle(std::as_bytes(std::span(bytes.data(), bytes.size())), "data.pkl");
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(TorchPickle, RefusesWhatAStateDictNeverHolds) {
  using namespace std::string_literals;
  const std::string proto = "\x80\x02"s;
  const struct {
    std::string pickle;
    const char* expected;
  } cases[] = {
      {proto + "}(K\x01K\x02u."s, "byte 8 (opcode 0x75): a dict key is an int, not a string"},
      {proto + "(X\x01\x00\x00\x00" "aX\x01\x00\x00\x00" "bt\x85Q."s, "persistent id is not ('storage'"},
      {proto + "cbuiltins\neval\n"s, "global 'builtins.eval' is not allowed"},
      {proto + "ctorch\nSomeStorage\n"s, "global 'torch.SomeStorage' is not allowed"},
      {proto + "}"s, "ends without a STOP opcode"},
      {proto + "X\xff\x00\x00\x00" "ab"s, "ends inside this opcode's argument"},
      {proto + "h\x05."s, "memo entry 5 was never stored"},
      {proto + "i"s, "opcode is not part of a torch.save state dict"},
      {proto + "}}."s, "STOP leaves 1 values on the stack"},
      {proto + "}.x"s, "1 bytes follow STOP"},
      {proto + "]."s, "holds a list, not a state dict"},
      {proto + "}}(X\x01\x00\x00\x00" "aK\x01ub."s, "BUILD sets the attribute 'a'"},
      {"\x80\x09}."s, "pickle protocol 9"},
      {proto + "X\x02\x00\x00\x00\xc0\xaf"s, "not valid UTF-8"},
      {proto + "t"s, "has no MARK to pop to"},
      {proto + "(R"s, "pops an empty stack (or across a MARK)"},
      {proto + "(X\x07\x00\x00\x00storagectorch\nFloatStorage\nX\x41\x00\x00\x00"s + std::string(65, '7') +
           "X\x03\x00\x00\x00" "cpuK\x01tQ."s,
       "key or location is too long"},
  };
  for (const auto& c : cases) {
    const std::string message = pickle_error(c.pickle);
    EXPECT_NE(message.find(c.expected), std::string::npos) << message;
  }
  // The accepted minimum: an empty (Ordered)Dict, with `_metadata` restored by BUILD.
  EXPECT_EQ(pickle_error(proto + "ccollections\nOrderedDict\n)R}(X\x09\x00\x00\x00_metadata}ub."s), "(no error)");
}

}  // namespace
}  // namespace loopvla
