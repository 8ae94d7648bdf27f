#include "agents/models.h"

#include <map>

#include "simulator/splitmix.h"

namespace navchat::agents {

namespace F = torch::nn::functional;

SoftDotAttentionImpl::SoftDotAttentionImpl(int64_t dim, int64_t ctx_dim) {
  linear_in = register_module("linear_in", torch::nn::Linear(torch::nn::LinearOptions(dim, ctx_dim).bias(false)));
  linear_out = register_module("linear_out",
                               torch::nn::Linear(torch::nn::LinearOptions(dim + ctx_dim, dim).bias(false)));
}

std::tuple<torch::Tensor, torch::Tensor> SoftDotAttentionImpl::forward(const torch::Tensor& h, const torch::Tensor& ctx,
                                                                       const torch::Tensor& mask) {
  const torch::Tensor q = linear_in(h).unsqueeze(2);            // [B, ctx_dim, 1]
  torch::Tensor scores = torch::bmm(ctx, q).squeeze(2);          // [B, L]
  if (mask.defined()) scores = scores.masked_fill(mask, -std::numeric_limits<float>::infinity());
  const torch::Tensor a = torch::softmax(scores, 1);
  const torch::Tensor c = torch::bmm(a.unsqueeze(1), ctx).squeeze(1);  // [B, ctx_dim]
  return {torch::tanh(linear_out(torch::cat({c, h}, 1))), a};
}

torch::Tensor SoftDotAttentionImpl::Steps(const torch::Tensor& h, const torch::Tensor& ctx, const torch::Tensor& mask) {
  torch::Tensor scores = torch::bmm(linear_in(h), ctx.transpose(1, 2));  // [B, J, L]
  scores = scores.masked_fill(mask.unsqueeze(1), -std::numeric_limits<float>::infinity());
  const torch::Tensor c = torch::bmm(torch::softmax(scores, 2), ctx);    // [B, J, ctx_dim]
  return torch::tanh(linear_out(torch::cat({c, h}, 2)));
}

NavigatorImpl::NavigatorImpl(const ModelSizes& s) : sizes(s) {
  embedding = register_module("embedding", torch::nn::Embedding(torch::nn::EmbeddingOptions(s.vocab, s.word_embedding).padding_idx(0)));
  encoder = register_module("encoder", torch::nn::LSTM(torch::nn::LSTMOptions(s.word_embedding, s.hidden).batch_first(true)));
  encoder_to_decoder = register_module("encoder_to_decoder", torch::nn::Linear(s.hidden, s.hidden));
  action_embedding = register_module("action_embedding", torch::nn::Embedding(kStartAction + 2, s.action_embedding));
  decoder = register_module("decoder", torch::nn::LSTMCell(s.action_embedding + NavigatorInputWidth(s), s.hidden));
  attention = register_module("attention", SoftDotAttention(s.hidden, s.hidden));
  decoder_out = register_module("decoder_out", torch::nn::Linear(s.hidden, kNavActions));
  critic = register_module("critic", torch::nn::Sequential(torch::nn::Linear(s.hidden, s.hidden), torch::nn::ReLU(),
                                                           torch::nn::Dropout(s.dropout), torch::nn::Linear(s.hidden, 1)));
  dropout = register_module("dropout", torch::nn::Dropout(s.dropout));
}

NavigatorState NavigatorImpl::Encode(const torch::Tensor& history) {
  // The LSTM over each row's real tokens only (what a packed sequence gives), run step by step with the
  // module's weights: libtorch's packed-sequence backward, like select()'s, re-zeroes the whole
  // sequence's gradient at every step; unbind() gives each step its own slice to differentiate.
  const int64_t B = history.size(0), L = history.size(1), H = sizes.hidden;
  const torch::Tensor mask = history.eq(0);
  const torch::Tensor x = Drop(embedding(history));  // [B, L, E]
  if (!torch::GradMode::is_enabled() && B == 1) {
    // Inference on one history (the agent servers'): the fused LSTM over its real tokens gives the same
    // states as the loop below, many times faster; the context is zero past them.
    const int64_t real = std::max<int64_t>(1, history.ne(0).sum().item<int64_t>());
    auto [out, hc] = encoder->forward(x.slice(1, 0, real));
    NavigatorState state;
    state.ctx = Drop(real < L ? torch::cat({out, torch::zeros({1, L - real, H})}, 1) : out);
    state.mask = mask;
    state.h = torch::tanh(encoder_to_decoder(std::get<0>(hc)[0]));
    state.c = std::get<1>(hc)[0];
    return state;
  }
  if (!torch::GradMode::is_enabled()) {
    // Inference on several histories (the step batcher's): the fused LSTM over a packed batch, each row
    // to its own length, the context zero past it: the states of the loop below.
    namespace rnn = torch::nn::utils::rnn;
    const torch::Tensor lengths = history.ne(0).sum(1).clamp_min(1);
    auto [out, hc] = encoder->forward_with_packed_input(rnn::pack_padded_sequence(x, lengths, true, false));
    NavigatorState state;
    state.ctx = Drop(std::get<0>(rnn::pad_packed_sequence(out, true, 0.0, L)));
    state.mask = mask;
    state.h = torch::tanh(encoder_to_decoder(std::get<0>(hc)[0]));
    state.c = std::get<1>(hc)[0];
    return state;
  }
  const torch::Tensor w_ih = encoder->named_parameters()["weight_ih_l0"], w_hh = encoder->named_parameters()["weight_hh_l0"];
  const torch::Tensor b = encoder->named_parameters()["bias_ih_l0"] + encoder->named_parameters()["bias_hh_l0"];
  const std::vector<torch::Tensor> gates_x =
      torch::addmm(b, x.reshape({B * L, -1}), w_ih.t()).reshape({B, L, 4 * H}).unbind(1);
  torch::Tensor h = torch::zeros({B, H}), c = torch::zeros({B, H});
  std::vector<torch::Tensor> outputs;
  outputs.reserve(L);
  const std::vector<torch::Tensor> real = history.ne(0).unsqueeze(2).to(torch::kFloat).unbind(1);  // L x [B, 1]
  for (int64_t t = 0; t < L; ++t) {
    const std::vector<torch::Tensor> g = (gates_x[t] + torch::mm(h, w_hh.t())).chunk(4, 1);
    const torch::Tensor i = torch::sigmoid(g[0]), f = torch::sigmoid(g[1]), cell = torch::tanh(g[2]), o = torch::sigmoid(g[3]);
    const torch::Tensor c_new = f * c + i * cell;
    const torch::Tensor h_new = o * torch::tanh(c_new);
    const torch::Tensor& keep = real[t];  // 1 while the row has tokens, else hold the state
    c = keep * c_new + (1 - keep) * c;
    h = keep * h_new + (1 - keep) * h;
    outputs.push_back(keep * h_new);
  }
  NavigatorState state;
  state.ctx = Drop(torch::stack(outputs, 1));
  state.mask = mask;
  state.h = torch::tanh(encoder_to_decoder(h));
  state.c = c;
  return state;
}

NavigatorState NavigatorImpl::EncodeShared(const std::vector<std::vector<int64_t>>& ids, const std::vector<int64_t>& group,
                                           int64_t L, const std::vector<uint64_t>& group_seeds,
                                           const std::vector<uint64_t>& row_seeds) {
  const int64_t B = static_cast<int64_t>(ids.size()), H = sizes.hidden;
  TORCH_CHECK(static_cast<int64_t>(group.size()) == B && static_cast<int64_t>(row_seeds.size()) == B,
              "EncodeShared: ", B, " rows, ", group.size(), " groups, ", row_seeds.size(), " seeds");
  // The tries: node (depth d, index k) is the k-th node made at depth d; each row's path through them.
  struct Node {
    int64_t parent, token;  // parent: its index at depth - 1 (-1 at depth 0)
    uint64_t seed;
  };
  std::vector<std::vector<Node>> depth;
  std::map<std::tuple<int64_t, int64_t, int64_t, int64_t>, int64_t> child;  // (group, depth, parent, token) -> index
  std::vector<int64_t> made(group_seeds.size(), 0);                          // nodes made in each group
  std::vector<std::vector<int64_t>> path(B);
  for (int64_t b = 0; b < B; ++b) {
    TORCH_CHECK(!ids[b].empty() && static_cast<int64_t>(ids[b].size()) <= L, "EncodeShared: row ", b, " has ",
                ids[b].size(), " ids for a context of ", L);
    const int64_t g = group[b];
    TORCH_CHECK(g >= 0 && g < static_cast<int64_t>(group_seeds.size()), "EncodeShared: row ", b, ": group ", g);
    int64_t parent = -1;
    for (size_t d = 0; d < ids[b].size(); ++d) {
      if (depth.size() <= d) depth.emplace_back();
      const auto [at, added] = child.try_emplace({g, static_cast<int64_t>(d), parent, ids[b][d]},
                                                 static_cast<int64_t>(depth[d].size()));
      if (added) {
        depth[d].push_back({parent, ids[b][d], group_seeds[g] ^ (0x9E3779B97F4A7C15ULL * static_cast<uint64_t>(++made[g]))});
      }
      parent = at->second;
      path[b].push_back(parent);
    }
  }
  const torch::Tensor w_ih = encoder->named_parameters()["weight_ih_l0"], w_hh = encoder->named_parameters()["weight_hh_l0"];
  const torch::Tensor bias = encoder->named_parameters()["bias_ih_l0"] + encoder->named_parameters()["bias_hh_l0"];
  std::vector<torch::Tensor> hs, cs;  // per depth [nodes, H]
  std::vector<int64_t> start;         // each depth's first row in the concatenation
  int64_t total = 0;
  for (size_t d = 0; d < depth.size(); ++d) {
    const int64_t n = static_cast<int64_t>(depth[d].size());
    std::vector<int64_t> tokens, parents;
    std::vector<uint64_t> seeds;
    for (const Node& node : depth[d]) {
      tokens.push_back(node.token);
      parents.push_back(node.parent);
      seeds.push_back(node.seed);
    }
    SetRowSeeds(std::move(seeds));
    const torch::Tensor x = Drop(embedding(torch::tensor(tokens, torch::kInt64)));  // [n, E]
    torch::Tensor gates = torch::addmm(bias, x, w_ih.t());
    torch::Tensor c_prev;
    if (d > 0) {
      const torch::Tensor p = torch::tensor(parents, torch::kInt64);
      gates = gates + torch::mm(hs[d - 1].index_select(0, p), w_hh.t());
      c_prev = cs[d - 1].index_select(0, p);
    }
    const std::vector<torch::Tensor> g = gates.chunk(4, 1);
    const torch::Tensor i = torch::sigmoid(g[0]), f = torch::sigmoid(g[1]), cell = torch::tanh(g[2]), o = torch::sigmoid(g[3]);
    const torch::Tensor c_new = d > 0 ? f * c_prev + i * cell : i * cell;
    hs.push_back(o * torch::tanh(c_new));
    cs.push_back(c_new);
    start.push_back(total);
    total += n;
  }
  SetRowSeeds(row_seeds);
  // Each row's context: its path's outputs, zero past its length (the concatenation's extra zero row).
  const torch::Tensor all_h = torch::cat({torch::cat(hs), torch::zeros({1, H})}), all_c = torch::cat(cs);
  std::vector<int64_t> ctx_index(B * L, total), last(B);
  for (int64_t b = 0; b < B; ++b) {
    for (size_t d = 0; d < path[b].size(); ++d) ctx_index[b * L + static_cast<int64_t>(d)] = start[d] + path[b][d];
    last[b] = start[path[b].size() - 1] + path[b].back();
  }
  const torch::Tensor last_index = torch::tensor(last, torch::kInt64);
  NavigatorState state;
  state.ctx = Drop(all_h.index_select(0, torch::tensor(ctx_index, torch::kInt64)).reshape({B, L, H}));
  torch::Tensor mask = torch::ones({B, L}, torch::kBool);
  for (int64_t b = 0; b < B; ++b) mask[b].slice(0, 0, static_cast<int64_t>(path[b].size())).fill_(false);
  state.mask = mask;
  state.h = torch::tanh(encoder_to_decoder(all_h.index_select(0, last_index)));
  state.c = all_c.index_select(0, last_index);
  return state;
}

NavigatorImpl::EncoderRun NavigatorImpl::RunEncoder(const torch::Tensor& tokens, const torch::Tensor& lengths,
                                                   const torch::Tensor& h0, const torch::Tensor& c0) {
  namespace rnn = torch::nn::utils::rnn;
  const torch::Tensor x = Drop(embedding(tokens));
  auto [out, hc] = encoder->forward_with_packed_input(rnn::pack_padded_sequence(x, lengths, true, false),
                                                      std::make_tuple(h0.unsqueeze(0), c0.unsqueeze(0)));
  return {std::get<0>(rnn::pad_packed_sequence(out, true, 0.0, tokens.size(1))), std::get<0>(hc)[0],
          std::get<1>(hc)[0]};
}

NavigatorState NavigatorImpl::StartDecoder(const torch::Tensor& ctx, const torch::Tensor& mask, const torch::Tensor& h,
                                           const torch::Tensor& c) {
  NavigatorState state;
  const int64_t n = ctx.size(1), L = mask.size(1);
  state.ctx = Drop(n < L ? torch::cat({ctx, torch::zeros({ctx.size(0), L - n, ctx.size(2)})}, 1) : ctx);
  state.mask = mask;
  state.h = torch::tanh(encoder_to_decoder(h));
  state.c = c;
  return state;
}

torch::Tensor NavigatorImpl::Step(NavigatorState& state, const torch::Tensor& prev_action, const torch::Tensor& feature) {
  Recur(state.h, state.c, prev_action, feature);
  auto [h_tilde, unused] = attention(Drop(state.h), state.ctx, state.mask);
  return decoder_out(h_tilde);
}

torch::Tensor NavigatorImpl::StepShared(torch::Tensor& h, torch::Tensor& c, const torch::Tensor& prev_action,
                                        const torch::Tensor& feature, const std::vector<NavigatorState>& contexts,
                                        const std::vector<int64_t>& context_of) {
  const int64_t B = h.size(0), H = sizes.hidden;
  Recur(h, c, prev_action, feature);
  const torch::Tensor hd = Drop(h);
  const torch::Tensor q = attention->linear_in(hd);  // [B, hidden]
  std::vector<std::vector<int64_t>> rows(contexts.size());
  for (int64_t b = 0; b < B; ++b) rows.at(static_cast<size_t>(context_of[b])).push_back(b);
  torch::Tensor mixed = torch::empty({B, H});
  for (size_t g = 0; g < contexts.size(); ++g) {
    if (rows[g].empty()) continue;
    // The context to its last real id: past it every position is padding, masked to zero weight.
    const torch::Tensor mask = contexts[g].mask[0].contiguous();
    const bool* padded = mask.data_ptr<bool>();
    int64_t real = mask.size(0);
    while (real > 1 && padded[real - 1]) --real;
    const torch::Tensor ctx = contexts[g].ctx[0].slice(0, 0, real);  // [real, hidden]
    const torch::Tensor idx = torch::tensor(rows[g], torch::kInt64);
    torch::Tensor scores = q.index_select(0, idx).mm(ctx.t());         // [rows, real]
    scores = scores.masked_fill(mask.slice(0, 0, real).unsqueeze(0), -std::numeric_limits<float>::infinity());
    mixed.index_copy_(0, idx, torch::softmax(scores, 1).mm(ctx));
  }
  const torch::Tensor h_tilde = torch::tanh(attention->linear_out(torch::cat({mixed, hd}, 1)));
  return decoder_out(h_tilde);
}

void NavigatorImpl::Recur(torch::Tensor& h, torch::Tensor& c, const torch::Tensor& prev_action, const torch::Tensor& feature) {
  const torch::Tensor x = Drop(torch::cat({action_embedding(prev_action), feature}, 1));
  std::tie(h, c) = decoder(x, std::make_tuple(h, c));
}

torch::Tensor NavigatorImpl::Attend(const torch::Tensor& queries, const torch::Tensor& ctx, const torch::Tensor& mask) {
  return decoder_out(attention->Steps(Drop(queries), ctx, mask));
}

torch::Tensor NavigatorImpl::Critic(const torch::Tensor& h) {
  // Linear-ReLU-Dropout-Linear, the dropout through Drop (the module's Dropout is its p).
  const torch::Tensor hidden = torch::relu(critic->at<torch::nn::LinearImpl>(0).forward(h));
  return critic->at<torch::nn::LinearImpl>(3).forward(Drop(hidden)).squeeze(1);
}

torch::Tensor NavigatorImpl::Drop(const torch::Tensor& x) {
  if (!is_training() || sizes.dropout <= 0) return x;
  if (row_seeds_.empty()) return dropout(x);
  TORCH_CHECK(x.size(0) <= static_cast<int64_t>(row_seeds_.size()), "row dropout: ", x.size(0), " rows, ",
              row_seeds_.size(), " seeds");
  const int64_t rows = x.size(0), per = rows > 0 ? x.numel() / rows : 0;
  const float keep = static_cast<float>(1.0 - sizes.dropout), scale = 1.0f / keep;
  torch::Tensor mask = torch::empty(x.sizes());
  float* m = mask.data_ptr<float>();
  const uint64_t call = drop_calls_++;
  for (int64_t r = 0; r < rows; ++r) {
    // From (seed, call), each row's elements in order, so a longer row (a batch padded further)
    // begins with the same mask.
    sim::SplitMix64 gen(row_seeds_[static_cast<size_t>(r)] ^ ((call + 1) * 0xD1B54A32D192ED03ULL));
    for (int64_t i = 0; i < per; ++i) m[r * per + i] = static_cast<float>(gen.Next() >> 40) * 0x1.0p-24f < keep ? scale : 0.0f;
  }
  return x * mask;
}

SpeakerImpl::SpeakerImpl(const ModelSizes& s) : sizes(s) {
  const int64_t half = s.hidden / 2;
  lstm = register_module("lstm", torch::nn::LSTM(torch::nn::LSTMOptions(s.feature, half).batch_first(true).bidirectional(true)));
  attention_layer = register_module("attention_layer", SoftDotAttention(s.hidden, s.feature));
  post_lstm = register_module("post_lstm", torch::nn::LSTM(torch::nn::LSTMOptions(s.hidden, half).batch_first(true).bidirectional(true)));
  embedding = register_module("embedding", torch::nn::Embedding(torch::nn::EmbeddingOptions(s.vocab, s.word_embedding).padding_idx(0)));
  decoder = register_module("decoder", torch::nn::LSTM(torch::nn::LSTMOptions(s.word_embedding, s.hidden).batch_first(true)));
  decoder_attention = register_module("decoder_attention", SoftDotAttention(s.hidden, s.hidden));
  projection = register_module("projection", torch::nn::Linear(s.hidden, s.vocab));
  dropout = register_module("dropout", torch::nn::Dropout(s.dropout));
  feature_dropout = register_module("feature_dropout", torch::nn::Dropout(s.feature_dropout));
}

std::tuple<torch::Tensor, torch::Tensor> SpeakerImpl::Encode(const torch::Tensor& img, const torch::Tensor& can,
                                                             const torch::Tensor& lengths) {
  const int64_t B = img.size(0), T = img.size(1);
  auto [x, hc] = lstm->forward(feature_dropout(can));
  x = dropout(x);                                                     // [B, T, hidden]
  // Each step attends over its own current-view feature (one element), as the reference does: the
  // softmax over one element is 1, so the attended context is that feature and SoftDotAttention is
  // tanh(W_out [feature; h]) (its linear_in has no effect on the output, there as here).
  const torch::Tensor views = feature_dropout(img).reshape({B * T, sizes.feature});
  const torch::Tensor mixed =
      torch::tanh(attention_layer->linear_out(torch::cat({views, x.reshape({B * T, sizes.hidden})}, 1)));
  auto [ctx, hc2] = post_lstm->forward(dropout(mixed.reshape({B, T, sizes.hidden})));
  const torch::Tensor mask = torch::arange(T).unsqueeze(0).ge(lengths.unsqueeze(1));  // true = padding
  return {dropout(ctx), mask};
}

torch::Tensor SpeakerImpl::Decode(const torch::Tensor& words, const torch::Tensor& ctx, const torch::Tensor& mask) {
  const int64_t B = words.size(0), W = words.size(1);
  auto [h, hc] = decoder->forward(dropout(embedding(words)));  // h0 = c0 = 0
  h = dropout(h);  // [B, W, hidden]
  return projection(dropout(decoder_attention->Steps(h, ctx, mask))).reshape({B, W, sizes.vocab});
}

torch::Tensor SpeakerImpl::DecodeStep(const torch::Tensor& word, std::tuple<torch::Tensor, torch::Tensor>& hc,
                                      const torch::Tensor& ctx, const torch::Tensor& mask) {
  const torch::Tensor x = dropout(embedding(word.unsqueeze(1)));  // [B, 1, E]
  torch::Tensor out;
  if (std::get<0>(hc).defined()) {
    std::tie(out, hc) = decoder->forward(x, hc);
  } else {
    std::tie(out, hc) = decoder->forward(x);
  }
  auto [att, unused] = decoder_attention(dropout(out.squeeze(1)), ctx, mask);
  return projection(dropout(att));
}

int64_t ParameterCount(const torch::nn::Module& module) {
  int64_t n = 0;
  for (const torch::Tensor& p : module.parameters()) n += p.numel();
  return n;
}

}  // namespace navchat::agents
