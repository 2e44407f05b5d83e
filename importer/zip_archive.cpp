#include "importer/zip_archive.h"

#include <algorithm>
#include <array>
#include <cstring>

#include "runtime/error.h"
#include "runtime/io/utf8.h"

namespace loopvla {
namespace {

constexpr uint32_t kLocalHeaderSignature = 0x04034b50;
constexpr uint32_t kCentralHeaderSignature = 0x02014b50;
constexpr uint32_t kEndSignature = 0x06054b50;
constexpr uint32_t kZip64EndSignature = 0x06064b50;
constexpr uint32_t kZip64LocatorSignature = 0x07064b50;
constexpr uint16_t kZip64ExtraId = 0x0001;
constexpr size_t kLocalHeaderSize = 30;
constexpr size_t kCentralHeaderSize = 46;
constexpr size_t kEndSize = 22;
constexpr size_t kZip64EndSize = 56;
constexpr size_t kZip64LocatorSize = 20;
constexpr uint32_t kMax32 = 0xFFFFFFFF;
constexpr uint16_t kMax16 = 0xFFFF;

[[noreturn]] void fail(const std::string& label, const std::string& what) { throw InputError(label + ": " + what); }

std::string at_byte(uint64_t offset) { return " (at byte " + std::to_string(offset) + ")"; }

// Little-endian reads; callers have checked that [at, at + N) lies inside `bytes`.
uint16_t le16(std::span<const std::byte> bytes, uint64_t at) {
  return static_cast<uint16_t>(static_cast<uint8_t>(bytes[at]) | (static_cast<uint8_t>(bytes[at + 1]) << 8));
}
uint32_t le32(std::span<const std::byte> bytes, uint64_t at) {
  return static_cast<uint32_t>(le16(bytes, at)) | (static_cast<uint32_t>(le16(bytes, at + 2)) << 16);
}
uint64_t le64(std::span<const std::byte> bytes, uint64_t at) {
  return static_cast<uint64_t>(le32(bytes, at)) | (static_cast<uint64_t>(le32(bytes, at + 4)) << 32);
}

// True when [begin, begin + size) lies inside [0, limit) without overflowing.
bool fits(uint64_t begin, uint64_t size, uint64_t limit) { return begin <= limit && size <= limit - begin; }

// What torch.save wrote before 1.6 (and with _use_new_zipfile_serialization=False): a bare pickle
// stream that starts with the pickled magic number 0x1950a86a20f9469cfc6c (PROTO 2, LONG1 10 bytes).
bool is_legacy_torch_file(std::span<const std::byte> file) {
  static constexpr std::array<uint8_t, 14> kLegacyStart = {0x80, 0x02, 0x8a, 0x0a, 0x6c, 0xfc, 0x9c,
                                                           0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19};
  return file.size() >= kLegacyStart.size() && std::memcmp(file.data(), kLegacyStart.data(), kLegacyStart.size()) == 0;
}

void check_zip_start(std::span<const std::byte> file, const std::string& label) {
  if (is_legacy_torch_file(file)) {
    fail(label, "legacy PyTorch format (torch.save before torch 1.6, or with _use_new_zipfile_serialization=False): "
                "only the zip archive format is read; re-save it with torch.save(obj, path) in torch >= 1.6");
  }
  if (file.size() < 4 || le32(file, 0) != kLocalHeaderSignature) {
    fail(label, "not a zip archive (a PyTorch checkpoint starts with the zip signature PK\\3\\4)");
  }
}

// The end-of-central-directory record is the last 22 bytes plus a comment of up to 64 KiB: the
// record whose comment length reaches exactly the end of the file.
uint64_t find_end_record(std::span<const std::byte> file, const std::string& label) {
  if (file.size() >= kEndSize) {
    const uint64_t last = file.size() - kEndSize;
    const uint64_t first = last > kMax16 ? last - kMax16 : 0;
    for (uint64_t at = last + 1; at-- > first;) {
      if (le32(file, at) == kEndSignature && le16(file, at + 20) == last - at) return at;
    }
  }
  fail(label, "no end-of-central-directory record: the file is truncated or not a complete zip archive (" +
                  std::to_string(file.size()) + " bytes)");
}

struct CentralDirectory {
  uint64_t offset = 0;
  uint64_t size = 0;
  uint64_t entries = 0;
  uint64_t end = 0;  // where the end records begin: the directory must stop there
};

// A 32-bit field of the classic record either holds the value or the zip64 sentinel.
void check_same(const std::string& label, const char* field, uint64_t classic, uint64_t sentinel, uint64_t zip64) {
  if (classic != sentinel && classic != zip64) {
    fail(label, std::string("end-of-central-directory ") + field + " " + std::to_string(classic) +
                    " disagrees with the zip64 record's " + std::to_string(zip64));
  }
}

CentralDirectory read_end_records(std::span<const std::byte> file, const std::string& label) {
  const uint64_t end = find_end_record(file, label);
  if (le16(file, end + 4) != 0 || le16(file, end + 6) != 0 || le16(file, end + 8) != le16(file, end + 10)) {
    fail(label, "the zip archive spans several disks, which PyTorch never writes");
  }
  CentralDirectory cd{le32(file, end + 16), le32(file, end + 12), le16(file, end + 10), end};
  const bool has_locator = end >= kZip64LocatorSize && le32(file, end - kZip64LocatorSize) == kZip64LocatorSignature;
  if (has_locator) {
    const uint64_t locator = end - kZip64LocatorSize;
    const uint64_t record = le64(file, locator + 8);
    if (le32(file, locator + 4) != 0 || le32(file, locator + 16) > 1) fail(label, "the zip64 archive spans several disks");
    if (!fits(record, kZip64EndSize, locator)) fail(label, "zip64 end record offset " + std::to_string(record) + " is outside the file");
    if (le32(file, record) != kZip64EndSignature) fail(label, "no zip64 end record where its locator points" + at_byte(record));
    if (le32(file, record + 16) != 0 || le32(file, record + 20) != 0 || le64(file, record + 24) != le64(file, record + 32)) {
      fail(label, "the zip64 archive spans several disks");
    }
    const CentralDirectory zip64{le64(file, record + 48), le64(file, record + 40), le64(file, record + 32), record};
    check_same(label, "entry count", cd.entries, kMax16, zip64.entries);
    check_same(label, "directory size", cd.size, kMax32, zip64.size);
    check_same(label, "directory offset", cd.offset, kMax32, zip64.offset);
    cd = zip64;
  } else if (cd.entries == kMax16 || cd.size == kMax32 || cd.offset == kMax32) {
    fail(label, "the end record asks for zip64 values but the zip64 locator is missing (truncated?)");
  }
  if (!fits(cd.offset, cd.size, cd.end)) {
    fail(label, "central directory [" + std::to_string(cd.offset) + ", +" + std::to_string(cd.size) +
                    ") runs past the end records at byte " + std::to_string(cd.end) + " (truncated?)");
  }
  if (cd.entries > cd.size / kCentralHeaderSize) {
    fail(label, std::to_string(cd.entries) + " entries cannot fit in a " + std::to_string(cd.size) + "-byte central directory");
  }
  return cd;
}

// Names become record lookups: only plain relative paths, no "." or ".." parts, no empty parts.
void check_entry_name(const std::string& name, const std::string& label, uint64_t at) {
  const auto bad = [&](const std::string& why) { fail(label, "zip entry name '" + name + "' " + why + at_byte(at)); };
  if (name.empty()) fail(label, "zip entry with an empty name" + at_byte(at));
  if (first_invalid_utf8(name)) bad("is not valid UTF-8");
  if (name.find('\0') != std::string::npos || name.find('\\') != std::string::npos) bad("holds a NUL or a backslash");
  if (name.front() == '/') bad("is absolute");
  size_t start = 0;
  while (start <= name.size()) {
    const size_t slash = std::min(name.find('/', start), name.size());
    const std::string_view part(name.data() + start, slash - start);
    if (part.empty() || part == "." || part == "..") bad("has an empty, '.' or '..' path part");
    start = slash + 1;
  }
}

struct Zip64Fields {
  uint64_t size;
  uint64_t compressed_size;
  uint64_t header_offset;
};

// Replaces the 32-bit fields that hold the sentinel by the zip64 extra field's 64-bit values, which
// appear in this order and only for the fields that need them.
void apply_zip64_extra(std::span<const std::byte> extra, Zip64Fields& f, const std::string& label, const std::string& name) {
  const bool need_any = f.size == kMax32 || f.compressed_size == kMax32 || f.header_offset == kMax32;
  uint64_t at = 0;
  while (at + 4 <= extra.size()) {
    const uint16_t id = le16(extra, at);
    const uint16_t length = le16(extra, at + 2);
    if (!fits(at + 4, length, extra.size())) break;
    if (id == kZip64ExtraId) {
      uint64_t field = at + 4;
      const uint64_t field_end = at + 4 + length;
      for (uint64_t* value : {&f.size, &f.compressed_size, &f.header_offset}) {
        if (*value != kMax32) continue;
        if (field + 8 > field_end) fail(label, "zip entry '" + name + "': zip64 extra field is too short");
        *value = le64(extra, field);
        field += 8;
      }
      return;
    }
    at += 4 + uint64_t{length};
  }
  if (at != extra.size()) fail(label, "zip entry '" + name + "': malformed extra field");
  if (need_any) fail(label, "zip entry '" + name + "' needs zip64 values but has no zip64 extra field");
}

// Checks the local header against the central entry and returns where the data begins.
uint64_t local_data_offset(std::span<const std::byte> file, const ZipEntry& e, uint16_t method, uint64_t cd_offset,
                           const std::string& label) {
  if (!fits(e.header_offset, kLocalHeaderSize, cd_offset)) {
    fail(label, "zip entry '" + e.name + "': local header offset " + std::to_string(e.header_offset) + " is outside the entry area");
  }
  if (le32(file, e.header_offset) != kLocalHeaderSignature) {
    fail(label, "zip entry '" + e.name + "': no local header where the central directory points" + at_byte(e.header_offset));
  }
  if (le16(file, e.header_offset + 8) != method) fail(label, "zip entry '" + e.name + "': local and central compression methods differ");
  const uint64_t name_length = le16(file, e.header_offset + 26);
  const uint64_t extra_length = le16(file, e.header_offset + 28);
  const uint64_t name_at = e.header_offset + kLocalHeaderSize;
  if (!fits(name_at, name_length + extra_length, cd_offset)) fail(label, "zip entry '" + e.name + "': local header runs into the central directory");
  if (name_length != e.name.size() || std::memcmp(file.data() + name_at, e.name.data(), e.name.size()) != 0) {
    fail(label, "zip entry '" + e.name + "': the local header names another file");
  }
  const uint64_t data = name_at + name_length + extra_length;
  if (!fits(data, e.size, cd_offset)) {
    fail(label, "zip entry '" + e.name + "': its " + std::to_string(e.size) + " bytes at byte " + std::to_string(data) +
                    " run past the entry area (truncated?)");
  }
  return data;
}

// Reads the central entry at `at`; returns the position of the next one.
uint64_t read_central_entry(std::span<const std::byte> file, uint64_t at, const CentralDirectory& cd, const std::string& label,
                            ZipEntry& e) {
  const uint64_t cd_end = cd.offset + cd.size;
  if (!fits(at, kCentralHeaderSize, cd_end) || le32(file, at) != kCentralHeaderSignature) {
    fail(label, "central directory entry is missing or malformed" + at_byte(at));
  }
  const uint16_t flags = le16(file, at + 8);
  const uint16_t method = le16(file, at + 10);
  const uint64_t name_length = le16(file, at + 28), extra_length = le16(file, at + 30), comment_length = le16(file, at + 32);
  const uint64_t variable = name_length + extra_length + comment_length;
  if (!fits(at + kCentralHeaderSize, variable, cd_end)) fail(label, "central directory entry runs past the directory" + at_byte(at));
  e.name.assign(reinterpret_cast<const char*>(file.data() + at + kCentralHeaderSize), name_length);
  check_entry_name(e.name, label, at);
  if ((flags & 0x1) != 0) fail(label, "zip entry '" + e.name + "' is encrypted");
  if (method != 0) {
    fail(label, "zip entry '" + e.name + "' is compressed (method " + std::to_string(method) +
                    "); PyTorch stores every record uncompressed, so this file was repacked by another tool");
  }
  e.crc32 = le32(file, at + 16);
  Zip64Fields f{le32(file, at + 24), le32(file, at + 20), le32(file, at + 42)};
  if (le16(file, at + 34) != 0) fail(label, "zip entry '" + e.name + "' is on another disk");
  apply_zip64_extra(file.subspan(at + kCentralHeaderSize + name_length, extra_length), f, label, e.name);
  if (f.size != f.compressed_size) fail(label, "zip entry '" + e.name + "' is stored but its sizes differ");
  e.size = f.size;
  e.header_offset = f.header_offset;
  e.data_offset = local_data_offset(file, e, method, cd.offset, label);
  return at + kCentralHeaderSize + variable;
}

// Entries (local header through data) may not share bytes: otherwise one record could alias
// another's data or header.
void check_no_overlap(const std::vector<ZipEntry>& entries, const std::string& label) {
  std::vector<const ZipEntry*> sorted;
  for (const auto& e : entries) sorted.push_back(&e);
  std::sort(sorted.begin(), sorted.end(), [](const ZipEntry* a, const ZipEntry* b) { return a->header_offset < b->header_offset; });
  for (size_t i = 1; i < sorted.size(); ++i) {
    if (sorted[i]->header_offset < sorted[i - 1]->data_offset + sorted[i - 1]->size) {
      fail(label, "zip entries '" + sorted[i - 1]->name + "' and '" + sorted[i]->name + "' overlap");
    }
  }
}

}  // namespace

const ZipEntry* ZipDirectory::find(const std::string& name) const {
  const auto it = index.find(name);
  return it == index.end() ? nullptr : &entries[it->second];
}

ZipDirectory parse_zip(std::span<const std::byte> file, const std::string& label) {
  check_zip_start(file, label);
  const CentralDirectory cd = read_end_records(file, label);
  ZipDirectory dir;
  dir.entries.resize(static_cast<size_t>(cd.entries));
  uint64_t at = cd.offset;
  for (size_t i = 0; i < dir.entries.size(); ++i) {
    at = read_central_entry(file, at, cd, label, dir.entries[i]);
    if (!dir.index.emplace(dir.entries[i].name, i).second) fail(label, "zip entry '" + dir.entries[i].name + "' appears twice");
  }
  if (at != cd.offset + cd.size) {
    fail(label, "central directory holds " + std::to_string(cd.offset + cd.size - at) + " bytes after its " +
                    std::to_string(cd.entries) + " entries");
  }
  check_no_overlap(dir.entries, label);
  return dir;
}

std::span<const std::byte> zip_entry_bytes(std::span<const std::byte> file, const ZipEntry& entry) {
  return file.subspan(entry.data_offset, entry.size);
}

uint32_t crc32(std::span<const std::byte> bytes) {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t n = 0; n < 256; ++n) {
      uint32_t c = n;
      for (int k = 0; k < 8; ++k) c = (c & 1) != 0 ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[n] = c;
    }
    return t;
  }();
  uint32_t c = 0xFFFFFFFFu;
  for (const std::byte b : bytes) c = table[(c ^ static_cast<uint8_t>(b)) & 0xFF] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

}  // namespace loopvla
