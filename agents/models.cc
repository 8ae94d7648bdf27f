#include "agents/models.h"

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

NavigatorImpl::NavigatorImpl(const ModelSizes& s) : sizes(s) {
  embedding = register_module("embedding", torch::nn::Embedding(torch::nn::EmbeddingOptions(s.vocab, s.word_embedding).padding_idx(0)));
  encoder = register_module("encoder", torch::nn::LSTM(torch::nn::LSTMOptions(s.word_embedding, s.hidden).batch_first(true)));
  encoder_to_decoder = register_module("encoder_to_decoder", torch::nn::Linear(s.hidden, s.hidden));
  action_embedding = register_module("action_embedding", torch::nn::Embedding(kStartAction + 2, s.action_embedding));
  decoder = register_module("decoder", torch::nn::LSTMCell(s.action_embedding + s.feature, s.hidden));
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
  const torch::Tensor x = dropout(embedding(history));  // [B, L, E]
  if (!torch::GradMode::is_enabled() && B == 1) {
    // Inference on one history (the agent servers'): the fused LSTM over its real tokens gives the same
    // states as the loop below, many times faster; the context is zero past them.
    const int64_t real = std::max<int64_t>(1, history.ne(0).sum().item<int64_t>());
    auto [out, hc] = encoder->forward(x.slice(1, 0, real));
    NavigatorState state;
    state.ctx = dropout(real < L ? torch::cat({out, torch::zeros({1, L - real, H})}, 1) : out);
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
    state.ctx = dropout(std::get<0>(rnn::pad_packed_sequence(out, true, 0.0, L)));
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
  state.ctx = dropout(torch::stack(outputs, 1));
  state.mask = mask;
  state.h = torch::tanh(encoder_to_decoder(h));
  state.c = c;
  return state;
}

NavigatorImpl::EncoderRun NavigatorImpl::RunEncoder(const torch::Tensor& tokens, const torch::Tensor& lengths,
                                                   const torch::Tensor& h0, const torch::Tensor& c0) {
  namespace rnn = torch::nn::utils::rnn;
  const torch::Tensor x = dropout(embedding(tokens));
  auto [out, hc] = encoder->forward_with_packed_input(rnn::pack_padded_sequence(x, lengths, true, false),
                                                      std::make_tuple(h0.unsqueeze(0), c0.unsqueeze(0)));
  return {std::get<0>(rnn::pad_packed_sequence(out, true, 0.0, tokens.size(1))), std::get<0>(hc)[0],
          std::get<1>(hc)[0]};
}

NavigatorState NavigatorImpl::StartDecoder(const torch::Tensor& ctx, const torch::Tensor& mask, const torch::Tensor& h,
                                           const torch::Tensor& c) {
  NavigatorState state;
  const int64_t n = ctx.size(1), L = mask.size(1);
  state.ctx = dropout(n < L ? torch::cat({ctx, torch::zeros({ctx.size(0), L - n, ctx.size(2)})}, 1) : ctx);
  state.mask = mask;
  state.h = torch::tanh(encoder_to_decoder(h));
  state.c = c;
  return state;
}

torch::Tensor NavigatorImpl::Step(NavigatorState& state, const torch::Tensor& prev_action, const torch::Tensor& feature) {
  const torch::Tensor x = dropout(torch::cat({action_embedding(prev_action), feature}, 1));
  auto [h, c] = decoder(x, std::make_tuple(state.h, state.c));
  state.h = h;
  state.c = c;
  auto [h_tilde, unused] = attention(dropout(h), state.ctx, state.mask);
  return decoder_out(h_tilde);
}

torch::Tensor NavigatorImpl::Critic(const torch::Tensor& h) { return critic->forward(h).squeeze(1); }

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
  // Each step attends over its own current-view feature (one element), as the reference does.
  const torch::Tensor views = feature_dropout(img).reshape({B * T, 1, sizes.feature});
  auto [mixed, unused] = attention_layer(x.reshape({B * T, sizes.hidden}), views);
  auto [ctx, hc2] = post_lstm->forward(dropout(mixed.reshape({B, T, sizes.hidden})));
  const torch::Tensor mask = torch::arange(T).unsqueeze(0).ge(lengths.unsqueeze(1));  // true = padding
  return {dropout(ctx), mask};
}

torch::Tensor SpeakerImpl::Decode(const torch::Tensor& words, const torch::Tensor& ctx, const torch::Tensor& mask) {
  const int64_t B = words.size(0), W = words.size(1);
  auto [h, hc] = decoder->forward(dropout(embedding(words)));  // h0 = c0 = 0
  h = dropout(h);
  // Attention per position: repeat the context for every word.
  const torch::Tensor flat_ctx = ctx.unsqueeze(1).expand({B, W, ctx.size(1), ctx.size(2)}).reshape({B * W, ctx.size(1), ctx.size(2)});
  const torch::Tensor flat_mask = mask.unsqueeze(1).expand({B, W, mask.size(1)}).reshape({B * W, mask.size(1)});
  auto [att, unused] = decoder_attention(h.reshape({B * W, sizes.hidden}), flat_ctx, flat_mask);
  return projection(dropout(att)).reshape({B, W, sizes.vocab});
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
