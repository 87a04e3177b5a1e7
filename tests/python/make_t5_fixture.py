"""Makes the tiny random T5 fixture the Rust T5 encoder is tested against (run once; the output
is committed). Needs torch, transformers, safetensors and tokenizers.

Usage: python make_t5_fixture.py OUT_DIR
Writes OUT_DIR/{model.safetensors, config.json, tokenizer.json, reference.json}.
"""
import json
import os
import sys

import torch
from tokenizers import Tokenizer, models, pre_tokenizers, decoders
from transformers import T5Config, T5EncoderModel

SENTENCES = [
    "Grasp the red cylinder and place it into the blue box.",
    "Pick up the yellow chip from the table and place it into the basket.",
    "stack the can",
]


def make_tokenizer():
    # A small Unigram vocabulary in T5's style: <pad>=0, </s>=1, <unk>=2, then pieces with
    # log-probability scores, "▁" marking a word start.
    pieces = [("<pad>", 0.0), ("</s>", 0.0), ("<unk>", 0.0)]
    words = ["grasp", "the", "red", "cylinder", "and", "place", "it", "into", "blue", "box",
             "pick", "up", "yellow", "chip", "from", "table", "basket", "stack", "can"]
    for i, w in enumerate(words):
        pieces.append(("\u2581" + w, -2.0 - 0.1 * i))
    for i, sub in enumerate(["\u2581", "s", "ed", "ing", ".", "a", "b", "c", "d", "e", "i", "k", "l", "n", "o", "p", "r", "t", "u", "y", "G", "P"]):
        pieces.append((sub, -6.0 - 0.05 * i))
    tokenizer = Tokenizer(models.Unigram(pieces, unk_id=2, byte_fallback=False))
    tokenizer.pre_tokenizer = pre_tokenizers.Metaspace(replacement="\u2581", prepend_scheme="always")
    tokenizer.decoder = decoders.Metaspace(replacement="\u2581", prepend_scheme="always")
    return tokenizer, len(pieces)


def main(out):
    os.makedirs(out, exist_ok=True)
    torch.manual_seed(0)
    tokenizer, vocab = make_tokenizer()
    tokenizer.save(os.path.join(out, "tokenizer.json"))
    config = T5Config(vocab_size=vocab, d_model=16, d_kv=4, d_ff=32, num_layers=2, num_heads=4,
                      relative_attention_num_buckets=8, relative_attention_max_distance=20,
                      feed_forward_proj="relu", dropout_rate=0.0, layer_norm_epsilon=1e-6)
    model = T5EncoderModel(config).eval()
    # Random init of T5 is tiny for relative biases; make them matter for the test.
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.5)
    model.save_pretrained(out, safe_serialization=True)
    references = []
    for sentence in SENTENCES:
        ids = tokenizer.encode(sentence).ids + [1]  # T5 appends </s>
        with torch.no_grad():
            hidden = model(input_ids=torch.tensor([ids])).last_hidden_state[0]
        references.append({"text": sentence, "ids": ids, "hidden": hidden.tolist()})
    json.dump({"references": references}, open(os.path.join(out, "reference.json"), "w"))
    print(f"wrote {out}: vocab {vocab}, {sum(p.numel() for p in model.parameters())} parameters")


if __name__ == "__main__":
    main(sys.argv[1])
