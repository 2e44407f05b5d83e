// What the packed weights of a generated runtime hold for the token embedding table
// (codegen/weights_layout.h): a BF16 checkpoint's table stays its own bf16 rows, 2 bytes a weight,
// whatever the precision (the interpreter's gather_bf16_rows rule); an F32 checkpoint's stays f32
// rows; a tied lm_head keeps its linear entry beside the bf16 rows. The sizes are checked against
// the tensor's shape and against weights.bin on disk; the projects are the CTest fixture's
// (tests/codegen/build_projects.sh), whose bit-identity with the interpreter tests/codegen_test.cpp
// checks (the BF16 ones gather through kernels::embed_bf16).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "codegen/weights_layout.h"
#include "graph/ops.h"
#include "importer/model_loader.h"
#include "passes/passes.h"
#include "runtime/packed_weights.h"
#include "test_util.h"

namespace loopvla {
namespace {

namespace fs = std::filesystem;
using test::read_text;
using codegen::Layout;

std::string work(const std::string& name) { return std::string(LOOPVLA_CODEGEN_WORK) + "/" + name; }

// The weight constant the graph's embed op gathers from.
ValueId embedding_table(const Graph& g) {
  for (ValueId id : g.top()) {
    const Node& n = g.node(id);
    if (n.kind == OpKind::kEmbed) return n.operands[0];
  }
  throw std::logic_error("the graph has no embed");
}

struct TableLayout {
  std::string name;
  int64_t vocab = 0, hidden = 0;
  DType dtype = DType::kF32;
  codegen::ConstantUse use;
  codegen::WeightsLayout layout;
};

TableLayout table_layout(const Graph& g) {
  TableLayout t;
  const ValueId table = embedding_table(g);
  const Node& n = g.node(table);
  t.name = attr_string(n, "name");
  t.vocab = n.type.dims[0];
  t.hidden = n.type.dims[1];
  t.dtype = n.type.dtype;
  const auto uses = codegen::constant_uses(g);
  t.use = uses.at(table);
  t.layout = codegen::layout_weights(g, uses);
  return t;
}

int64_t file_payload_bytes(const std::string& project) { return static_cast<int64_t>(fs::file_size(work(project + "/weights.bin")) - kPackedWeightsHeaderBytes); }

// BF16 checkpoints, at f32 precision (small-f32, bundled) and at bf16 precision (small-bf16).
TEST(CodegenLayout, Bf16EmbeddingTableIsHeldAsItsBf16Rows) {
  const std::pair<const char*, const char*> cases[] = {
      {"small-f32-opt.safetensors", "small-f32-rt"}, {"small-bf16-opt.safetensors", "small-bf16-rt"}, {"bundled-opt.safetensors", "bundled-rt"}};
  for (const auto& [model, project] : cases) {
    SCOPED_TRACE(model);
    Graph g = load_graph(work(model));
    const TableLayout t = table_layout(g);
    ASSERT_EQ(t.dtype, DType::kBF16);
    EXPECT_TRUE(t.use.bf16_rows);
    EXPECT_FALSE(t.use.plain);
    const codegen::PackedEntry& rows = t.layout.find(t.name, Layout::kBf16Rows);
    EXPECT_EQ(rows.bytes, t.vocab * t.hidden * 2);
    EXPECT_EQ(rows.shape, (std::vector<int64_t>{t.vocab, t.hidden}));
    EXPECT_THROW(t.layout.find(t.name, Layout::kFloats), std::logic_error) << "an f32 copy of the table is still packed";
    // weights.bin on disk is exactly the payload this layout describes (the fixture built it).
    EXPECT_EQ(file_payload_bytes(project), t.layout.payload_bytes);
    // The same graph with the table read as plain floats (the layout before bf16 rows): the file
    // would be one f32 copy bigger, minus the bf16 rows (rows of 2*hidden bytes, 64-aligned here).
    auto as_floats = codegen::constant_uses(g);
    as_floats.at(embedding_table(g)) = {.plain = true, .linear = t.use.linear, .bf16 = t.use.bf16, .bf16_rows = false};
    const codegen::WeightsLayout before = codegen::layout_weights(g, as_floats);
    EXPECT_EQ(before.find(t.name, Layout::kFloats).bytes, t.vocab * t.hidden * 4);
    EXPECT_EQ(before.payload_bytes - t.layout.payload_bytes, t.vocab * t.hidden * 2);
    EXPECT_NE(before.hash, t.layout.hash) << "the layout hash must tell the two apart";
    const std::string source = read_text(work(std::string(project) + "/model.cpp"));
    EXPECT_NE(source.find("k::embed_bf16("), std::string::npos);
    EXPECT_NE(source.find("bf16 rows for k::embed_bf16"), std::string::npos);
    EXPECT_EQ(source.find("k::embed("), std::string::npos);
  }
}

// F32 checkpoints keep the f32 table: there are no bf16 bits to keep.
TEST(CodegenLayout, F32EmbeddingTableStaysF32Rows) {
  for (const auto& [model, project] : {std::pair<std::string, const char*>{work("vision-loop.safetensors"), "vision-rt"}, {test::data_path("hf-tiny/qwen2"), "qwen2-rt"}}) {
    SCOPED_TRACE(model);
    Graph g = load_graph(model);
    fold_vision_constants(g);  // as codegen does first: the tower's grid-fixed tables become constants
    const TableLayout t = table_layout(g);
    ASSERT_EQ(t.dtype, DType::kF32);
    EXPECT_TRUE(t.use.plain);
    EXPECT_FALSE(t.use.bf16_rows);
    EXPECT_EQ(t.layout.find(t.name, Layout::kFloats).bytes, t.vocab * t.hidden * 4);
    EXPECT_THROW(t.layout.find(t.name, Layout::kBf16Rows), std::logic_error);
    EXPECT_EQ(file_payload_bytes(project), t.layout.payload_bytes);
    EXPECT_EQ(read_text(work(std::string(project) + "/model.cpp")).find("k::embed_bf16("), std::string::npos);
  }
}

// A tied BF16 lm_head (the synth qwen3 decoder ties it): the embedding gathers bf16 rows, the
// logits multiply the linear entry packed from the same tensor, and no f32 copy is held.
TEST(CodegenLayout, TiedBf16TableKeepsItsLinearEntryBesideTheRows) {
  Graph g = load_graph(work("tied-hf"));
  const TableLayout t = table_layout(g);
  ASSERT_EQ(t.dtype, DType::kBF16);
  EXPECT_TRUE(t.use.bf16_rows);
  EXPECT_TRUE(t.use.linear);
  EXPECT_FALSE(t.use.plain);
  EXPECT_EQ(t.layout.find(t.name, Layout::kBf16Rows).bytes, t.vocab * t.hidden * 2);
  EXPECT_NO_THROW(t.layout.find(t.name, Layout::kLinear));
  EXPECT_THROW(t.layout.find(t.name, Layout::kFloats), std::logic_error);
  EXPECT_EQ(file_payload_bytes("tied-rt"), t.layout.payload_bytes);
  const auto r = test::run_cli("verify " + work("tied-hf") + " " + work("tied-rt") + " --random-inputs --seed 5 --seq-len 24 --atol 0 --rtol 0");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("ok   logits"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("ok   hidden_states"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace loopvla
