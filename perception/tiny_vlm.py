"""Build a tiny random LLaVA-style model folder offline (tests and smoke runs only).

No VLM weights can be downloaded on the project's machines, so the real ``from_pretrained`` ->
prompt -> ``generate`` -> decode -> parse path is exercised on a model with random weights: a CLIP
vision tower and a Llama text model of hidden size 32, a word-level tokenizer (whose vocabulary has
"yes"/"no" tokens, so the yes-probability path runs too), ``CLIPImageProcessor`` +
``LlavaProcessor`` with a small chat template. It builds in well under a second and is ~130 kB.
**Its answers are meaningless**: nothing measured with it says anything about accuracy.

``python -m perception tiny-vlm DIR`` writes one.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["TINY_CHAT_TEMPLATE", "TINY_VOCAB", "build_tiny_vlm"]

TINY_VOCAB = (
    "<pad>", "<unk>", "<s>", "</s>", "<image>", "USER:", "ASSISTANT:",
    "yes", "no", "Yes", "No", "Yes.", "No.", "is", "there", "the", "robot", "holding", "a", "an", "in", "its",
    "right", "left", "hand", "hand?", "on", "table", "table?", "object", "fork", "egg", "cup", "sponge",
    "plate", "banana", "tennis", "ball", "massage", "sauce", "bottle", "surface", "curved", "Answer", "with", "or",
    "no.", "Is", "robot's", "large", "dome-shaped", "?", ".", ",",
)
TINY_CHAT_TEMPLATE = (
    "{% for m in messages %}{{ m['role'].upper() }}: {% for c in m['content'] %}"
    "{% if c['type'] == 'image' %}<image> {% else %}{{ c['text'] }} {% endif %}{% endfor %}{% endfor %}"
    "{% if add_generation_prompt %}ASSISTANT:{% endif %}"
)


def build_tiny_vlm(out_dir: str | Path, *, seed: int = 0, chat_template: bool = True, hidden_size: int = 32) -> Path:
    """Write a tiny random LLaVA model + processor to ``out_dir`` with ``save_pretrained``.

    Args:
        out_dir: folder to write (created).
        seed: torch seed of the random weights.
        chat_template: give the processor a chat template (False: the plain-prompt path is used).
        hidden_size: width of the vision and text models (>= 64 if it is to be loaded in 4-bit NF4).

    Returns:
        ``out_dir`` as a Path.
    """
    import torch
    from tokenizers import AddedToken, Tokenizer, models, pre_tokenizers
    from transformers import (
        CLIPImageProcessor,
        CLIPVisionConfig,
        LlamaConfig,
        LlavaConfig,
        LlavaForConditionalGeneration,
        LlavaProcessor,
        PreTrainedTokenizerFast,
    )

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    vocab = {w: i for i, w in enumerate(TINY_VOCAB)}
    word_level = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    word_level.pre_tokenizer = pre_tokenizers.WhitespaceSplit()
    tokenizer = PreTrainedTokenizerFast(tokenizer_object=word_level, unk_token="<unk>", pad_token="<pad>",
                                        bos_token="<s>", eos_token="</s>")
    # The processor expands <image> into one token per patch with no spaces between: it must be an
    # added (split-out) token, or the whitespace pre-tokenizer sees one unknown word.
    tokenizer.add_tokens([AddedToken("<image>", special=True, normalized=False)], special_tokens=True)
    image_size, patch = 32, 8
    vision = CLIPVisionConfig(hidden_size=hidden_size, intermediate_size=2 * hidden_size, num_hidden_layers=1,
                              num_attention_heads=2, image_size=image_size, patch_size=patch, projection_dim=hidden_size)
    text = LlamaConfig(vocab_size=len(TINY_VOCAB), hidden_size=hidden_size, intermediate_size=2 * hidden_size,
                       num_hidden_layers=1, num_attention_heads=2, num_key_value_heads=2, max_position_embeddings=256,
                       pad_token_id=vocab["<pad>"], bos_token_id=vocab["<s>"], eos_token_id=vocab["</s>"])
    config = LlavaConfig(vision_config=vision, text_config=text, image_token_index=vocab["<image>"],
                         vision_feature_layer=-1, vision_feature_select_strategy="default")
    torch.manual_seed(seed)
    model = LlavaForConditionalGeneration(config).eval()
    image_processor = CLIPImageProcessor(size={"shortest_edge": image_size},
                                         crop_size={"height": image_size, "width": image_size})
    processor = LlavaProcessor(image_processor=image_processor, tokenizer=tokenizer, patch_size=patch,
                               vision_feature_select_strategy="default", image_token="<image>",
                               num_additional_image_tokens=1, chat_template=TINY_CHAT_TEMPLATE if chat_template else None)
    model.save_pretrained(out)
    processor.save_pretrained(out)
    return out
