// The IR's text form: printable, parseable, round-trips exactly (print(parse(print(g))) ==
// print(g)). Values are renumbered in print order, so the text does not depend on arena layout.
//
//   loopvla.graph 1
//   seq_bound = 4096
//   %0 = input() {name = "input_ids"} : i64[S]
//   %1 = weight @model.embed_tokens.weight : bf16[256, 64]
//   %2 = embed(%1, %0) : f32[S, 64] "embed"
//   %3 = loop(%2) {bound = 8, carried = 1} : f32[S, 64] "loop" {
//     ^(%4 : f32[S, 64], %5 : i64[])
//     ...
//     yield(%9)
//   }
//   output "hidden_states" = %10
//
// Attribute values: integers (3), floats (1e-06, 2.0: always with '.', 'e', inf or nan), strings
// ("causal"), integer lists ([24, 20, 20]) and float lists (f[0.5, 1.0]).
#pragma once

#include <string>

#include "graph/ir.h"

namespace loopvla {

std::string print_graph(const Graph& graph);

// Parses `text` into `graph`, whose weight table must already hold the weights the text names.
// Throws InputError with the line number. Does not verify; call verify_graph afterwards.
void parse_graph(const std::string& text, Graph& graph);

}  // namespace loopvla
