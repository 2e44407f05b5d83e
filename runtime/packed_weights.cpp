#include "runtime/packed_weights.h"

#include <algorithm>
#include <cstring>
#include <sstream>
#include <vector>

#include "runtime/error.h"
#include "runtime/mapped_file.h"

namespace loopvla {
namespace {

uint64_t read_u64(const std::byte* p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | static_cast<uint64_t>(p[i]);
  return v;
}

void write_u64(std::byte* p, uint64_t v) {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<std::byte>((v >> (8 * i)) & 0xff);
}

std::string hex(uint64_t v) {
  std::ostringstream out;
  out << "0x" << std::hex << v;
  return out.str();
}

uint64_t mix(uint64_t h, uint64_t word) {
  h ^= word * 0x9e3779b97f4a7c15ull;
  h = (h ^ (h >> 29)) * 0xbf58476d1ce4e5b9ull;
  return h ^ (h >> 32);
}

}  // namespace

void PackedChecksum::block(const std::byte* data) {
  for (int l = 0; l < 4; ++l) {
    uint64_t word;
    std::memcpy(&word, data + 8 * l, 8);
    lanes_[l] = mix(lanes_[l], word);
  }
}

void PackedChecksum::update(const std::byte* data, size_t size) {
  total_ += size;
  if (pending_size_ > 0) {
    const size_t take = std::min(size, sizeof pending_ - pending_size_);
    std::memcpy(pending_ + pending_size_, data, take);
    pending_size_ += take;
    data += take;
    size -= take;
    if (pending_size_ < sizeof pending_) return;
    block(pending_);
    pending_size_ = 0;
  }
  for (; size >= 32; data += 32, size -= 32) block(data);
  std::memcpy(pending_, data, size);
  pending_size_ = size;
}

uint64_t PackedChecksum::finish() const {
  uint64_t h = mix(mix(lanes_[0], lanes_[1]), mix(lanes_[2], lanes_[3]));
  for (size_t i = 0; i < pending_size_; ++i) h = mix(h, static_cast<uint64_t>(pending_[i]));
  return mix(h, total_);
}

uint64_t packed_weights_checksum(const std::byte* data, size_t size) {
  PackedChecksum sum;
  sum.update(data, size);
  return sum.finish();
}

void packed_weights_header(uint64_t layout_hash, uint64_t payload_bytes, uint64_t checksum, std::byte header[64]) {
  std::memset(header, 0, 64);
  std::memcpy(header, kPackedWeightsMagic, 8);
  write_u64(header + 8, kPackedWeightsVersion | (kPackedWeightsHeaderBytes << 32));
  write_u64(header + 16, layout_hash);
  write_u64(header + 24, payload_bytes);
  write_u64(header + 32, checksum);
}

PackedWeights::PackedWeights(const std::string& path, uint64_t expected_layout_hash) : file_(std::make_unique<MappedFile>(path)) {
  const auto bytes = file_->bytes();
  const std::string where = "weights file " + path + ": ";
  if (bytes.size() < kPackedWeightsHeaderBytes) throw InputError(where + "shorter than its 64-byte header (" + std::to_string(bytes.size()) + " bytes)");
  const std::byte* h = bytes.data();
  if (std::memcmp(h, kPackedWeightsMagic, 8) != 0) throw InputError(where + "not a packed weights file (bad magic)");
  const uint64_t version_and_size = read_u64(h + 8);
  const uint64_t version = version_and_size & 0xffffffffu, header_bytes = version_and_size >> 32;
  if (version != kPackedWeightsVersion) {
    const std::string older = version < kPackedWeightsVersion ? " (written by an older loopvla)" : "";
    throw InputError(where + "format version " + std::to_string(version) + older + ", this runtime reads version " + std::to_string(kPackedWeightsVersion) +
                     "; regenerate the code and the weights together (loopvla build)");
  }
  if (header_bytes != kPackedWeightsHeaderBytes) throw InputError(where + "header size " + std::to_string(header_bytes) + " is not 64");
  const uint64_t layout = read_u64(h + 16);
  if (layout != expected_layout_hash) {
    throw InputError(where + "packed for a different model (layout hash " + hex(layout) + ", this code expects " + hex(expected_layout_hash) +
                     "); regenerate the code and the weights together");
  }
  payload_bytes_ = read_u64(h + 24);
  if (payload_bytes_ != bytes.size() - kPackedWeightsHeaderBytes) {
    throw InputError(where + "header says " + std::to_string(payload_bytes_) + " payload bytes, the file has " +
                     std::to_string(bytes.size() - kPackedWeightsHeaderBytes) + " (truncated or padded)");
  }
  for (uint64_t i = 40; i < kPackedWeightsHeaderBytes; ++i) {
    if (h[i] != std::byte{0}) throw InputError(where + "header byte " + std::to_string(i) + " is not zero (reserved): the header is corrupt");
  }
  payload_ = h + kPackedWeightsHeaderBytes;
  checksum_ = read_u64(h + 32);
}

void PackedWeights::verify_payload() const {
  PackedChecksum sum;
  std::vector<std::byte> buffer(size_t{4} << 20);
  file_->stream(kPackedWeightsHeaderBytes, payload_bytes_, buffer, [&](std::span<const std::byte> chunk) { sum.update(chunk.data(), chunk.size()); });
  const uint64_t got = sum.finish();
  if (got != checksum_) {
    throw InputError("weights file " + file_->path() + ": checksum mismatch (header " + hex(checksum_) + ", payload " + hex(got) + "): the file is corrupt");
  }
}

PackedWeights::~PackedWeights() = default;

}  // namespace loopvla
