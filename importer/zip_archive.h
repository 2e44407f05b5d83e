// The zip container of PyTorch checkpoints (torch.save since 1.6), read without trusting it.
//
// PyTorch (miniz) writes every entry STORED (uncompressed), pads each local header's extra field
// so the data starts on a 64-byte boundary, always writes the zip64 end records, and puts sizes
// in the central directory (the local headers carry zeros and a data descriptor follows). So a
// reader needs the central directory only: it is parsed field by field, every offset is checked
// against the file, entries may not overlap, names must be plain relative paths, and anything a
// PyTorch file never holds (compression, encryption, several disks) is a named error. Entries are
// byte ranges of the file image: nothing is copied.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <unordered_map>
#include <vector>

namespace loopvla {

struct ZipEntry {
  std::string name;
  uint64_t header_offset = 0;  // the local file header
  uint64_t data_offset = 0;    // first byte of the stored data
  uint64_t size = 0;           // stored = uncompressed size
  uint32_t crc32 = 0;          // as the central directory records it
};

struct ZipDirectory {
  std::vector<ZipEntry> entries;                  // central-directory order
  std::unordered_map<std::string, size_t> index;  // name -> position in `entries`

  const ZipEntry* find(const std::string& name) const;
};

// Parses and validates the central directory of the file image `file`. `label` names the file in
// errors. Throws InputError; the message says when the file is a legacy (pre-zip) torch.save file.
ZipDirectory parse_zip(std::span<const std::byte> file, const std::string& label);

// The entry's bytes inside `file` (the image parse_zip validated).
std::span<const std::byte> zip_entry_bytes(std::span<const std::byte> file, const ZipEntry& entry);

// CRC-32 (ISO-HDLC, the zip polynomial) of `bytes`.
uint32_t crc32(std::span<const std::byte> bytes);

}  // namespace loopvla
