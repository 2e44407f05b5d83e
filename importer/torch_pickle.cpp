#include "importer/torch_pickle.h"

#include <deque>
#include <unordered_map>
#include <utility>

#include "runtime/error.h"
#include "runtime/io/utf8.h"

namespace loopvla {
namespace {

// Opcodes, as Python's pickle.py names them. Only these are interpreted; any other byte fails.
enum Opcode : uint8_t {
  kMark = '(', kStop = '.', kBinInt = 'J', kBinInt1 = 'K', kBinInt2 = 'M', kNone = 'N', kBinPersId = 'Q',
  kReduce = 'R', kBinUnicode = 'X', kEmptyList = ']', kAppend = 'a', kBuild = 'b', kGlobal = 'c', kAppends = 'e',
  kBinGet = 'h', kLongBinGet = 'j', kBinPut = 'q', kLongBinPut = 'r', kSetItem = 's', kTuple = 't', kSetItems = 'u',
  kEmptyDict = '}', kEmptyTuple = ')', kProto = 0x80, kTuple1 = 0x85, kTuple2 = 0x86, kTuple3 = 0x87, kNewTrue = 0x88,
  kNewFalse = 0x89, kLong1 = 0x8a, kShortBinUnicode = 0x8c, kBinUnicode8 = 0x8d, kStackGlobal = 0x93, kMemoize = 0x94,
  kFrame = 0x95,
};

enum class Kind { kNone, kBool, kInt, kString, kTuple, kList, kDict, kGlobal, kStorage, kTensor };
enum class Callable { kOrderedDict, kRebuildTensor, kRebuildParameter, kStorageType };

const char* kind_name(Kind k) {
  static constexpr const char* kNames[] = {"None", "bool", "int", "str", "tuple", "list", "dict", "global", "storage", "tensor"};
  return kNames[static_cast<int>(k)];
}

std::string a_kind(Kind k) {
  const std::string name = kind_name(k);
  return (name.find_first_of("aeiou") == 0 ? "an " : "a ") + name;
}

struct Value {
  Kind kind = Kind::kNone;
  int64_t integer = 0;                                    // kInt, kBool
  std::string text;                                       // kString; kGlobal: the storage type name
  Callable callable = Callable::kOrderedDict;             // kGlobal
  std::vector<const Value*> items;                        // kTuple, kList
  std::vector<std::pair<std::string, const Value*>> entries;  // kDict, in insertion order
  std::unordered_map<std::string, size_t> keys;           // kDict: key -> position in entries
  PickledStorage storage;                                 // kStorage
  PickledTensor tensor;                                   // kTensor (name still empty)
};

// The storage types torch defines, with the dtype each holds. Only three are read; the others
// are known so that a state dict with an int64 buffer fails by naming the tensor, not the global.
struct StorageType {
  const char* name;
  const char* dtype_text;
  std::optional<DType> dtype;
};
constexpr StorageType kStorageTypes[] = {
    {"FloatStorage", "float32", DType::kF32},     {"HalfStorage", "float16", DType::kF16},
    {"BFloat16Storage", "bfloat16", DType::kBF16}, {"DoubleStorage", "float64", std::nullopt},
    {"LongStorage", "int64", std::nullopt},       {"IntStorage", "int32", std::nullopt},
    {"ShortStorage", "int16", std::nullopt},      {"CharStorage", "int8", std::nullopt},
    {"ByteStorage", "uint8", std::nullopt},       {"BoolStorage", "bool", std::nullopt},
    {"ComplexFloatStorage", "complex64", std::nullopt}, {"ComplexDoubleStorage", "complex128", std::nullopt},
    {"QInt8Storage", "qint8", std::nullopt},      {"QUInt8Storage", "quint8", std::nullopt},
    {"QInt32Storage", "qint32", std::nullopt},    {"QUInt4x2Storage", "quint4x2", std::nullopt},
    {"QUInt2x4Storage", "quint2x4", std::nullopt}, {"UntypedStorage", "untyped bytes", std::nullopt},
};

const StorageType* find_storage_type(std::string_view name) {
  for (const auto& t : kStorageTypes) {
    if (name == t.name) return &t;
  }
  return nullptr;
}

constexpr const char* kWrapperKeys[] = {"state_dict", "model", "module"};

// Values the memo lets a pickle reference many times are copied into each tensor: bounding them
// keeps a small file from asking for a quadratic amount of memory. Real ones are far smaller
// (keys are decimal numbers, locations "cpu" or "cuda:N", PyTorch allows 64 dimensions).
constexpr size_t kMaxDims = 64;
constexpr size_t kMaxStorageText = 64;

class Unpickler {
 public:
  Unpickler(std::span<const std::byte> bytes, const std::string& label) : bytes_(bytes), label_(label) {}

  const Value* run() {
    while (true) {
      op_start_ = pos_;
      op_ = u8();
      if (op_ == kStop) return finish();
      step();
    }
  }

  [[noreturn]] void fail(const std::string& what) const {
    throw InputError(label_ + ": byte " + std::to_string(op_start_) + " (opcode 0x" + hex(op_) + "): " + what);
  }

 private:
  static std::string hex(uint8_t b) {
    static constexpr char kDigits[] = "0123456789abcdef";
    return {kDigits[b >> 4], kDigits[b & 15]};
  }

  // --- reading the byte stream ---
  std::string_view take(uint64_t n) {
    if (n > bytes_.size() - pos_) fail("the pickle ends inside this opcode's argument (truncated?)");
    const std::string_view out(reinterpret_cast<const char*>(bytes_.data() + pos_), static_cast<size_t>(n));
    pos_ += static_cast<size_t>(n);
    return out;
  }
  uint64_t le(int n) {
    const std::string_view b = take(static_cast<uint64_t>(n));
    uint64_t v = 0;
    for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<uint8_t>(b[static_cast<size_t>(i)]);
    return v;
  }
  uint8_t u8() {
    if (pos_ >= bytes_.size()) {
      op_start_ = pos_;
      fail("the pickle ends without a STOP opcode (truncated?)");
    }
    return static_cast<uint8_t>(bytes_[pos_++]);
  }
  std::string line() {
    constexpr size_t kMaxLine = 256;  // module and attribute names; torch's are far shorter
    std::string out;
    while (true) {
      if (pos_ >= bytes_.size()) fail("GLOBAL's name runs past the end of the pickle");
      const char c = static_cast<char>(bytes_[pos_++]);
      if (c == '\n') return out;
      if (out.size() == kMaxLine) fail("GLOBAL's name is longer than " + std::to_string(kMaxLine) + " bytes");
      out.push_back(c);
    }
  }
  std::string utf8(std::string_view text) {
    if (first_invalid_utf8(text)) fail("string is not valid UTF-8");
    return std::string(text);
  }

  // --- the stack ---
  Value* make(Kind kind) {
    Value& v = arena_.emplace_back();
    v.kind = kind;
    return &v;
  }
  void push(const Value* v) { stack_.push_back(v); }
  const Value* pop() {
    if (stack_.size() <= (marks_.empty() ? 0 : marks_.back())) fail("pops an empty stack (or across a MARK)");
    const Value* v = stack_.back();
    stack_.pop_back();
    return v;
  }
  const Value* top() {
    if (stack_.size() <= (marks_.empty() ? 0 : marks_.back())) fail("needs a value on the stack");
    return stack_.back();
  }
  std::vector<const Value*> pop_to_mark() {
    if (marks_.empty()) fail("has no MARK to pop to");
    std::vector<const Value*> items(stack_.begin() + static_cast<std::ptrdiff_t>(marks_.back()), stack_.end());
    stack_.resize(marks_.back());
    marks_.pop_back();
    return items;
  }
  // Containers on the stack are mutated in place (SETITEM, APPEND, BUILD) like Python's objects.
  Value* mutable_top(Kind kind, const char* what) {
    const Value* v = top();
    if (v->kind != kind) fail(std::string(what) + " needs " + a_kind(kind) + " below it, found " + a_kind(v->kind));
    return const_cast<Value*>(v);
  }

  void push_tuple(std::vector<const Value*> items) {
    Value* t = make(Kind::kTuple);
    t->items = std::move(items);
    push(t);
  }
  void push_int(int64_t v, Kind kind = Kind::kInt) {
    Value* i = make(kind);
    i->integer = v;
    push(i);
  }
  void push_string(std::string s) {
    Value* v = make(Kind::kString);
    v->text = std::move(s);
    push(v);
  }

  // LONG1: a little-endian two's-complement integer of n bytes; storage sizes need at most 8.
  void push_long1() {
    const uint64_t n = le(1);
    if (n > 8) fail("integer of " + std::to_string(n) + " bytes is larger than any size in a state dict");
    uint64_t v = n == 0 ? 0 : le(static_cast<int>(n));
    if (n > 0 && n < 8 && (v >> (8 * n - 1)) != 0) v |= ~uint64_t{0} << (8 * n);  // sign-extend
    push_int(static_cast<int64_t>(v));
  }

  void memo_put(uint64_t index) { memo_[index] = top(); }
  void memo_get(uint64_t index) {
    const auto it = memo_.find(index);
    if (it == memo_.end()) fail("memo entry " + std::to_string(index) + " was never stored");
    push(it->second);
  }

  void step();
  void op_global(const std::string& module, const std::string& name);
  void op_persistent_id();
  void op_reduce();
  void op_build();
  void set_items(const std::vector<const Value*>& pairs);
  void append_items(const std::vector<const Value*>& items);
  const Value* rebuild_tensor(const std::vector<const Value*>& args);
  const Value* finish();

  std::span<const std::byte> bytes_;
  const std::string& label_;
  size_t pos_ = 0;
  size_t op_start_ = 0;
  uint8_t op_ = 0;
  std::deque<Value> arena_;  // owns every value; pointers stay valid, cycles cannot leak
  std::vector<const Value*> stack_;
  std::vector<size_t> marks_;  // stack sizes at each open MARK
  std::unordered_map<uint64_t, const Value*> memo_;
};

void Unpickler::step() {
  switch (op_) {
    case kProto: {
      const uint64_t version = le(1);
      if (version < 2 || version > 5) fail("pickle protocol " + std::to_string(version) + " (torch.save writes 2)");
      break;
    }
    case kFrame: le(8); break;  // protocol 4 framing: the frame's opcodes simply follow
    case kMark: marks_.push_back(stack_.size()); break;
    case kEmptyDict: push(make(Kind::kDict)); break;
    case kEmptyList: push(make(Kind::kList)); break;
    case kEmptyTuple: push_tuple({}); break;
    case kTuple: push_tuple(pop_to_mark()); break;
    case kTuple1: { const Value* a = pop(); push_tuple({a}); break; }
    case kTuple2: { const Value* b = pop(); const Value* a = pop(); push_tuple({a, b}); break; }
    case kTuple3: { const Value* c = pop(); const Value* b = pop(); const Value* a = pop(); push_tuple({a, b, c}); break; }
    case kNone: push(make(Kind::kNone)); break;
    case kNewTrue: push_int(1, Kind::kBool); break;
    case kNewFalse: push_int(0, Kind::kBool); break;
    case kBinInt: push_int(static_cast<int32_t>(static_cast<uint32_t>(le(4)))); break;
    case kBinInt1: push_int(static_cast<int64_t>(le(1))); break;
    case kBinInt2: push_int(static_cast<int64_t>(le(2))); break;
    case kLong1: push_long1(); break;
    case kBinUnicode: push_string(utf8(take(le(4)))); break;
    case kShortBinUnicode: push_string(utf8(take(le(1)))); break;
    case kBinUnicode8: push_string(utf8(take(le(8)))); break;
    case kGlobal: { const std::string module = line(); op_global(module, line()); break; }
    case kStackGlobal: {
      const Value* name = pop();
      const Value* module = pop();
      if (module->kind != Kind::kString || name->kind != Kind::kString) fail("STACK_GLOBAL needs two strings");
      op_global(module->text, name->text);
      break;
    }
    case kBinPersId: op_persistent_id(); break;
    case kReduce: op_reduce(); break;
    case kBuild: op_build(); break;
    case kSetItem: { const Value* value = pop(); const Value* key = pop(); set_items({key, value}); break; }
    case kSetItems: set_items(pop_to_mark()); break;
    case kAppend: append_items({pop()}); break;
    case kAppends: append_items(pop_to_mark()); break;
    case kBinPut: memo_put(le(1)); break;
    case kLongBinPut: memo_put(le(4)); break;
    case kMemoize: memo_put(memo_.size()); break;
    case kBinGet: memo_get(le(1)); break;
    case kLongBinGet: memo_get(le(4)); break;
    default: fail("opcode is not part of a torch.save state dict; refusing to interpret it");
  }
}

void Unpickler::op_global(const std::string& module, const std::string& name) {
  Value* g = make(Kind::kGlobal);
  if (module == "collections" && name == "OrderedDict") {
    g->callable = Callable::kOrderedDict;
  } else if (module == "torch._utils" && name == "_rebuild_tensor_v2") {
    g->callable = Callable::kRebuildTensor;
  } else if (module == "torch._utils" && name == "_rebuild_parameter") {
    g->callable = Callable::kRebuildParameter;
  } else if (module == "torch" && find_storage_type(name) != nullptr) {
    g->callable = Callable::kStorageType;
    g->text = name;
  } else {
    fail("global '" + module + "." + name + "' is not allowed: a state dict uses only collections.OrderedDict, "
         "torch._utils._rebuild_tensor_v2, torch._utils._rebuild_parameter and torch.<type>Storage "
         "(nothing was imported or run)");
  }
  push(g);
}

// torch.save's persistent id for a storage: ('storage', torch.<type>Storage, key, location, numel).
void Unpickler::op_persistent_id() {
  const Value* pid = pop();
  const auto bad = [&](const std::string& why) {
    fail("persistent id is not ('storage', torch.<type>Storage, key, location, numel): " + why);
  };
  if (pid->kind != Kind::kTuple) bad("it is " + a_kind(pid->kind));
  if (pid->items.size() != 5) bad("it has " + std::to_string(pid->items.size()) + " items");
  const auto& it = pid->items;
  if (it[0]->kind != Kind::kString || it[0]->text != "storage") bad("the first item is not 'storage'");
  if (it[1]->kind != Kind::kGlobal || it[1]->callable != Callable::kStorageType) bad("the second item is not a storage type");
  if (it[2]->kind != Kind::kString || it[3]->kind != Kind::kString) bad("key or location is not a string");
  if (it[4]->kind != Kind::kInt || it[4]->integer < 0) bad("numel is not a non-negative integer");
  if (it[2]->text.size() > kMaxStorageText || it[3]->text.size() > kMaxStorageText) bad("key or location is too long");
  Value* s = make(Kind::kStorage);
  const StorageType* type = find_storage_type(it[1]->text);
  s->storage = PickledStorage{type->name, type->dtype, it[2]->text, it[3]->text, static_cast<uint64_t>(it[4]->integer)};
  push(s);
}

bool is_empty_dict(const Value* v) { return v->kind == Kind::kDict && v->entries.empty(); }

bool is_int_tuple(const Value* v) {
  if (v->kind != Kind::kTuple) return false;
  for (const Value* i : v->items) {
    if (i->kind != Kind::kInt) return false;
  }
  return true;
}

// _rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad, backward_hooks[, metadata]).
// Only the argument types are checked here; the view is checked once the tensor has its name.
const Value* Unpickler::rebuild_tensor(const std::vector<const Value*>& a) {
  if (a.size() != 6 && a.size() != 7) fail("_rebuild_tensor_v2 takes 6 or 7 arguments, got " + std::to_string(a.size()));
  if (a[0]->kind != Kind::kStorage) fail("_rebuild_tensor_v2's storage is " + a_kind(a[0]->kind));
  if (a[1]->kind != Kind::kInt || !is_int_tuple(a[2]) || !is_int_tuple(a[3])) {
    fail("_rebuild_tensor_v2 needs an integer offset and integer tuples for size and stride");
  }
  if (a[2]->items.size() > kMaxDims || a[3]->items.size() > kMaxDims) fail("tensor has more than " + std::to_string(kMaxDims) + " dimensions");
  if (a[4]->kind != Kind::kBool) fail("_rebuild_tensor_v2's requires_grad is not a bool");
  if (!is_empty_dict(a[5])) fail("_rebuild_tensor_v2's backward hooks must be an empty OrderedDict");
  if (a.size() == 7 && a[6]->kind != Kind::kNone && !is_empty_dict(a[6])) fail("tensor metadata (a tensor subclass state) is not supported");
  Value* t = make(Kind::kTensor);
  t->tensor.storage = a[0]->storage;
  if (a[1]->integer < 0) fail("_rebuild_tensor_v2's storage offset " + std::to_string(a[1]->integer) + " is negative");
  t->tensor.storage_offset = static_cast<uint64_t>(a[1]->integer);
  for (const Value* d : a[2]->items) t->tensor.shape.push_back(d->integer);
  for (const Value* s : a[3]->items) t->tensor.stride.push_back(s->integer);
  return t;
}

void Unpickler::op_reduce() {
  const Value* args = pop();
  const Value* callable = pop();
  if (callable->kind != Kind::kGlobal) fail("REDUCE calls " + a_kind(callable->kind));
  if (args->kind != Kind::kTuple) fail("REDUCE's arguments are " + a_kind(args->kind) + ", not a tuple");
  const auto& a = args->items;
  switch (callable->callable) {
    case Callable::kOrderedDict:
      if (!a.empty()) fail("OrderedDict is called with arguments; torch.save passes none");
      push(make(Kind::kDict));
      return;
    case Callable::kRebuildTensor: push(rebuild_tensor(a)); return;
    case Callable::kRebuildParameter:
      if (a.size() != 3 || a[0]->kind != Kind::kTensor || a[1]->kind != Kind::kBool || !is_empty_dict(a[2])) {
        fail("_rebuild_parameter takes (tensor, requires_grad, empty backward hooks)");
      }
      push(a[0]);
      return;
    case Callable::kStorageType: fail("a storage type is called; it may only name a persistent id's type");
  }
}

// Module.state_dict() returns an OrderedDict with a `_metadata` attribute (module versions),
// which pickle restores with BUILD. It is accepted and ignored; no other attribute is.
void Unpickler::op_build() {
  const Value* state = pop();
  mutable_top(Kind::kDict, "BUILD");
  if (state->kind != Kind::kDict) fail("BUILD's state is " + a_kind(state->kind) + ", not a dict");
  for (const auto& [key, value] : state->entries) {
    if (key != "_metadata") fail("BUILD sets the attribute '" + key + "'; only a state dict's '_metadata' is accepted");
  }
}

void Unpickler::set_items(const std::vector<const Value*>& pairs) {
  if (pairs.size() % 2 != 0) fail("SETITEMS has an odd number of items");
  Value* dict = mutable_top(Kind::kDict, "SETITEM");
  for (size_t i = 0; i < pairs.size(); i += 2) {
    if (pairs[i]->kind != Kind::kString) fail("a dict key is " + a_kind(pairs[i]->kind) + ", not a string");
    const auto [it, inserted] = dict->keys.emplace(pairs[i]->text, dict->entries.size());
    if (inserted) {
      dict->entries.emplace_back(pairs[i]->text, pairs[i + 1]);
    } else {
      dict->entries[it->second].second = pairs[i + 1];  // Python keeps the last value of a key
    }
  }
}

void Unpickler::append_items(const std::vector<const Value*>& items) {
  Value* list = mutable_top(Kind::kList, "APPEND");
  list->items.insert(list->items.end(), items.begin(), items.end());
}

const Value* Unpickler::finish() {
  const Value* result = pop();
  if (!stack_.empty() || !marks_.empty()) fail("STOP leaves " + std::to_string(stack_.size()) + " values on the stack");
  if (pos_ != bytes_.size()) fail(std::to_string(bytes_.size() - pos_) + " bytes follow STOP");
  return result;
}

[[noreturn]] void fail_tensor(const std::string& label, const std::string& name, const std::string& what) {
  throw InputError(label + ": tensor '" + name + "': " + what);
}

// A contiguous (row-major) view: the element count fits in 64 bits, each dimension's stride is
// the product of the later sizes (size-1 dimensions may hold any stride, as torch allows), and
// the view ends inside its storage.
void check_view(const PickledTensor& t, const std::string& label) {
  if (!t.storage.dtype) {
    const StorageType* type = find_storage_type(t.storage.type_name);
    fail_tensor(label, t.name, std::string("dtype ") + type->dtype_text + " (torch." + type->name +
                                   ") is not supported; only float32, float16 and bfloat16 tensors are read");
  }
  if (t.shape.size() != t.stride.size()) fail_tensor(label, t.name, "size and stride have different lengths");
  uint64_t elements = 1;
  for (const int64_t d : t.shape) {
    if (d < 0) fail_tensor(label, t.name, "negative size " + std::to_string(d));
    if (__builtin_mul_overflow(elements, static_cast<uint64_t>(d), &elements)) fail_tensor(label, t.name, "element count overflows");
  }
  uint64_t expected = 1;
  for (size_t i = t.shape.size(); i-- > 0;) {
    if (elements != 0 && t.shape[i] != 1 && t.stride[i] != static_cast<int64_t>(expected)) {
      fail_tensor(label, t.name, "is not contiguous: stride " + std::to_string(t.stride[i]) + " of dimension " + std::to_string(i) +
                                     " should be " + std::to_string(expected) + " (save tensor.contiguous())");
    }
    expected *= static_cast<uint64_t>(t.shape[i]);  // cannot overflow: bounded by `elements`
  }
  if (t.storage_offset > t.storage.numel || elements > t.storage.numel - t.storage_offset) {
    fail_tensor(label, t.name, "needs elements [" + std::to_string(t.storage_offset) + ", +" + std::to_string(elements) +
                                   ") but its storage '" + t.storage.key + "' holds " + std::to_string(t.storage.numel));
  }
}

TorchStateDict extract_state_dict(const Value* root, const std::string& label) {
  if (root->kind != Kind::kDict) throw InputError(label + ": holds " + a_kind(root->kind) + ", not a state dict");
  TorchStateDict out;
  const Value* dict = root;
  if (root->entries.size() == 1 && root->entries[0].second->kind == Kind::kDict) {
    for (const char* key : kWrapperKeys) {
      if (root->entries[0].first == key) {
        out.wrapper_key = key;
        dict = root->entries[0].second;
      }
    }
  }
  for (const auto& [name, value] : dict->entries) {
    if (value->kind != Kind::kTensor) {
      throw InputError(label + ": entry '" + name + "' is " + a_kind(value->kind) +
                       ", not a tensor: only a flat name -> tensor state dict is read");
    }
    PickledTensor t = value->tensor;
    t.name = name;
    check_view(t, label);
    out.tensors.push_back(std::move(t));
  }
  return out;
}

}  // namespace

TorchStateDict parse_torch_pickle(std::span<const std::byte> pickle, const std::string& label) {
  Unpickler unpickler(pickle, label);
  return extract_state_dict(unpickler.run(), label);
}

}  // namespace loopvla
