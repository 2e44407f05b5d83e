// The packed weights file of a generated runtime: every tensor the generated code reads, laid out
// for SIMD loads and mapped at start, behind a header the code checks before trusting a byte.
//
//   offset  size  field
//        0     8  magic "LVPACKW\0"
//        8     4  format version (kPackedWeightsVersion), little-endian u32
//       12     4  header bytes (64)
//       16     8  layout hash: of the tensor table the code was generated with (names, kinds,
//                 offsets, sizes); code and file must agree
//       24     8  payload bytes
//       32     8  payload checksum (packed_weights_checksum)
//       40    24  zero
//       64     …  payload: tensors at 64-byte aligned offsets, as the generated table says
//
// Float tensors are f32; linear weights are in kernels::pack_linear_weights layout, or, in a
// bf16-precision model, kernels::pack_bf16_linear_weights panels of bf16 bits; quantized weights
// keep their integer payload and scales (panel order for linears, raw where decoded at open); a
// BF16 embedding table read as floats only by the embedding ("bf16-rows") is the checkpoint's own
// bf16 bits, row-major, [vocab, hidden] (kernels::embed_bf16 widens the rows a step gathers), so
// the vocabulary-sized table costs what it costs in the checkpoint, not twice that.
//
// Versions: 1 (f32 and quantized entries only); 2 adds bf16 linear panels, and the runtime's
// threaded kernels. A file of another version is refused by name: regenerate it with the code.
// bf16-rows entries came later within version 2, deliberately: the header is unchanged, and the
// entry kinds are the generated table's business, which the layout hash covers (each entry's
// layout name, shape, offset and size). A runtime generated before bf16-rows existed, given a file
// that holds such an entry (or the reverse), is refused by the layout hash at open, since code and
// file are generated together; bumping the version would only have refused, besides, the files
// whose tables did not change (F32 checkpoints).
//
// Integrity, and what open costs: opening checks the header only (magic, version, header size,
// layout hash, payload size against the file's, reserved bytes zero), which takes microseconds
// whatever the model's size, and leaves the payload unread: its pages come in as the first step
// touches them. The payload checksum is checked on demand (verify_payload; the C API's
// policy_verify_weights; `policy --check-weights`), one sequential pass over the file (about a
// second per 2 GB from the page cache here). The trade-off: a payload corrupted on disk after
// `loopvla build` is not noticed by open itself — a step would compute with the damaged weights —
// so a deployment verifies once where integrity matters (after installing weights.bin, at boot,
// or on a background thread beside the control loop: verification only reads the file).
// Checking every byte at open cost 3.8-4.6 s on the 2.26 GB Qwen3-VL-2B 3x8 runtime: most of it
// the page faults of touching a mapping, which the step pays later anyway, lazily.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

namespace loopvla {

class MappedFile;

inline constexpr char kPackedWeightsMagic[8] = {'L', 'V', 'P', 'A', 'C', 'K', 'W', '\0'};
inline constexpr uint32_t kPackedWeightsVersion = 2;
inline constexpr uint64_t kPackedWeightsHeaderBytes = 64;
inline constexpr uint64_t kPackedWeightsAlignment = 64;

// A 64-bit checksum of a byte stream (four interleaved multiply-xorshift lanes over 8-byte words,
// at memory speed). Fed in pieces or at once, the same bytes give the same value.
class PackedChecksum {
 public:
  void update(const std::byte* data, size_t size);
  uint64_t finish() const;

 private:
  void block(const std::byte* data);
  uint64_t lanes_[4] = {0x243f6a8885a308d3ull, 0x13198a2e03707344ull, 0xa4093822299f31d0ull, 0x082efa98ec4e6c89ull};
  std::byte pending_[32] = {};
  size_t pending_size_ = 0;
  uint64_t total_ = 0;
};

uint64_t packed_weights_checksum(const std::byte* data, size_t size);

// The 64-byte header for a payload of `payload_bytes` whose checksum is `checksum`.
void packed_weights_header(uint64_t layout_hash, uint64_t payload_bytes, uint64_t checksum, std::byte header[64]);

class PackedWeights {
 public:
  // Maps `path` and checks the header: magic, version, sizes, layout hash, reserved bytes (not the
  // payload checksum: verify_payload). Throws InputError naming the path and the field that does
  // not match. Never reads the payload.
  PackedWeights(const std::string& path, uint64_t expected_layout_hash);
  ~PackedWeights();
  PackedWeights(const PackedWeights&) = delete;
  PackedWeights& operator=(const PackedWeights&) = delete;

  const std::byte* payload() const { return payload_; }
  uint64_t payload_bytes() const { return payload_bytes_; }

  // Recomputes the payload's checksum, reading the file once with pread (the mapping's page
  // tables stay as they are), and throws InputError "... checksum mismatch ...: the file is
  // corrupt" naming the path when it differs from the header's. Safe beside readers of payload().
  void verify_payload() const;

 private:
  std::unique_ptr<MappedFile> file_;
  const std::byte* payload_ = nullptr;
  uint64_t payload_bytes_ = 0;
  uint64_t checksum_ = 0;  // the header's
};

}  // namespace loopvla
