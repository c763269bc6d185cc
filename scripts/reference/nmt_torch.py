"""The PyTorch twin of wayfinder's encoder-decoder (src/nmt/model.rs), for fixtures and benchmarks.

Same parameters and names as our model: source/target embeddings, a GRU encoder (bidirectional with
half the hidden size per direction when attention is on), a GRU decoder started from the encoder's
final state(s), Luong "general" attention (w_a, w_c) and the output layer.
"""
import torch
import torch.nn as nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

PAD, UNK, EOS = 0, 1, 2


class Seq2Seq(nn.Module):
    def __init__(self, vocab, emb, hidden, bidirectional=False, attention=False):
        super().__init__()
        self.bidirectional = bidirectional
        self.attention = attention
        enc_h = hidden // 2 if bidirectional else hidden
        self.src = nn.Embedding(vocab, emb)
        self.tgt = nn.Embedding(vocab, emb)
        self.enc = nn.GRU(emb, enc_h, batch_first=True, bidirectional=bidirectional)
        self.dec = nn.GRU(emb, hidden, batch_first=True)
        if attention:
            self.w_a = nn.Linear(hidden, hidden, bias=False)
            self.w_c = nn.Linear(2 * hidden, hidden, bias=False)
        self.out = nn.Linear(hidden, vocab)

    def encode(self, src, lengths=None):
        x = self.src(src)
        if lengths is not None:
            packed = pack_padded_sequence(x, lengths, batch_first=True, enforce_sorted=False)
            outs, h = self.enc(packed)
            outs, _ = pad_packed_sequence(outs, batch_first=True, total_length=src.shape[1])
        else:
            outs, h = self.enc(x)
        h = torch.cat([h[0], h[1]], dim=1) if self.bidirectional else h[0]
        mask = src == PAD if lengths is not None else torch.zeros_like(src, dtype=torch.bool)
        keys = self.w_a(outs) if self.attention else None
        return outs, h, keys, mask

    def features(self, outs, keys, mask, states):
        if not self.attention:
            return states
        scores = states @ keys.transpose(1, 2)
        scores = scores.masked_fill(mask.unsqueeze(1), -1e9)
        w = torch.softmax(scores, dim=2)
        return torch.tanh(self.w_c(torch.cat([w @ outs, states], dim=2)))

    def forward(self, src, tgt, lengths=None):
        outs, h, keys, mask = self.encode(src, lengths)
        inp = torch.cat([torch.full_like(tgt[:, :1], EOS), tgt[:, :-1]], dim=1)
        inp = inp.masked_fill(inp == PAD, PAD)
        states, _ = self.dec(self.tgt(inp), h.unsqueeze(0))
        return self.out(self.features(outs, keys, mask, states))

    @torch.no_grad()
    def greedy(self, src, max_len, lengths=None):
        outs, h, keys, mask = self.encode(src, lengths)
        h = h.unsqueeze(0)
        last = torch.full((src.shape[0], 1), EOS, dtype=torch.long)
        done = torch.zeros(src.shape[0], dtype=torch.bool)
        result = []
        for _ in range(max_len):
            s, h = self.dec(self.tgt(last), h)
            logits = self.out(self.features(outs, keys, mask, s))[:, 0]
            logits[:, PAD] = -1e9
            logits[:, UNK] = -1e9
            last = logits.argmax(1, keepdim=True)
            result.append(last)
            done |= last[:, 0] == EOS
            if bool(done.all()):
                break
        return torch.cat(result, 1)
