"""Tiny randomly initialised vision-language models, built offline in a test.

:func:`build_tiny_vlm` (LLaVA-style): a byte-level BPE tokenizer trained in milliseconds on
a few sentences (so option letters, "Yes" and "No" are single tokens), a two-layer CLIP
vision tower on 32 x 32 images with 8 x 8 patches, a two-layer Llama of width 32, a
``LlavaProcessor`` with a chat template and an ``<image>`` token. :func:`build_tiny_idefics3`:
the same sizes as an Idefics3 model (SmolVLM's architecture: pixel-shuffled image tokens
between ``<fake_token_around_image>`` markers, "User:" / "Assistant:" turns). Saved with
``save_pretrained`` each is about 0.3 MB and loads like any Hugging Face model directory
(``AutoProcessor`` + ``AutoModelForImageTextToText``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

SPECIALS = ("<|pad|>", "<|im_start|>", "<|im_end|>", "<image>")

CHAT_TEMPLATE = (
    "{% for message in messages %}<|im_start|>{{ message['role'] }}\n"
    "{% if message['content'] is string %}{{ message['content'] }}{% else %}"
    "{% for part in message['content'] %}{% if part['type'] == 'image' %}<image>{% else %}"
    "{{ part['text'] }}{% endif %}{% endfor %}{% endif %}<|im_end|>\n{% endfor %}"
    "{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)

CORPUS = (
    "A B C D Yes No. Answer with the option's letter from the given choices directly.",
    "Consider the indoor scenario, analyze the provided image and list all the objects you observe.",
    "sofa, red\nchair, blue\ntable, brown\nbed, white\nlamp, yellow\ntv, black\nplant, green",
    "Question: where is the sofa? kitchen bedroom bathroom living room office hallway",
    "In the current view you see: a chair at (1.0, 2.0). Are you confident? Answer Yes or No.",
)


IDEFICS3_SPECIALS = (
    "<|pad|>", "<|im_start|>", "<end_of_utterance>", "<image>", "<fake_token_around_image>", "<global-img>"
)  # fmt: skip

IDEFICS3_TEMPLATE = (
    "<|im_start|>{% for message in messages %}{{ message['role'] | capitalize }}:"
    "{% for part in message['content'] %}{% if part['type'] == 'image' %}<image>{% else %}"
    "{{ part['text'] }}{% endif %}{% endfor %}<end_of_utterance>\n{% endfor %}"
    "{% if add_generation_prompt %}Assistant:{% endif %}"
)


def _tokenizer(specials: tuple[str, ...], eos: str, **extra: str) -> Any:
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    bpe = Tokenizer(models.BPE())
    bpe.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    bpe.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=600, special_tokens=list(specials), initial_alphabet=pre_tokenizers.ByteLevel.alphabet()
    )
    bpe.train_from_iterator(list(CORPUS) * 20, trainer)
    # transformers leaves TokenizersBackend.__init__ (PreTrainedTokenizerFast) unannotated
    return PreTrainedTokenizerFast(  # type: ignore[no-untyped-call]
        tokenizer_object=bpe, pad_token="<|pad|>", bos_token="<|im_start|>", eos_token=eos, extra_special_tokens=extra
    )


def _llama(tokenizer: Any, hidden: int = 32) -> Any:
    from transformers import LlamaConfig

    return LlamaConfig(
        vocab_size=len(tokenizer),
        hidden_size=hidden,
        intermediate_size=2 * hidden,
        num_hidden_layers=2,
        num_attention_heads=2,
        num_key_value_heads=2,
        max_position_embeddings=1024,
        pad_token_id=tokenizer.pad_token_id,
        bos_token_id=tokenizer.bos_token_id,
        eos_token_id=tokenizer.eos_token_id,
    )


def _save(model: Any, processor: Any, tokenizer: Any, directory: Path) -> Path:
    model.generation_config.eos_token_id = tokenizer.eos_token_id
    model.generation_config.pad_token_id = tokenizer.pad_token_id
    directory.mkdir(parents=True, exist_ok=True)
    model.save_pretrained(directory)
    processor.save_pretrained(directory)
    return directory


def build_tiny_vlm(directory: Path, seed: int = 0) -> Path:
    """Write the tiny LLaVA-style model, its tokenizer and its processor into ``directory``."""
    import torch
    from transformers import (
        CLIPImageProcessorPil,
        CLIPVisionConfig,
        LlavaConfig,
        LlavaForConditionalGeneration,
        LlavaProcessor,
    )

    tokenizer = _tokenizer(SPECIALS, "<|im_end|>", image_token="<image>")
    text = _llama(tokenizer)
    vision = CLIPVisionConfig(
        hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2, image_size=32, patch_size=8
    )
    config = LlavaConfig(
        vision_config=vision,
        text_config=text,
        # an alias of image_token_index (LlavaConfig.attribute_map) the typed signature lacks
        image_token_id=tokenizer.convert_tokens_to_ids("<image>"),  # type: ignore[call-arg]
        vision_feature_layer=-1,
        vision_feature_select_strategy="default",
    )
    torch.manual_seed(seed)
    model = LlavaForConditionalGeneration(config)
    images = CLIPImageProcessorPil(size={"shortest_edge": 32}, crop_size={"height": 32, "width": 32})
    processor = LlavaProcessor(  # type: ignore[no-untyped-call]  # transformers: __init__ unannotated
        image_processor=images,
        tokenizer=tokenizer,
        patch_size=8,
        vision_feature_select_strategy="default",
        chat_template=CHAT_TEMPLATE,
        image_token="<image>",
        num_additional_image_tokens=1,
    )
    return _save(model, processor, tokenizer, directory)


def build_tiny_idefics3(directory: Path, seed: int = 0, hidden: int = 32) -> Path:
    """Write the tiny Idefics3 (SmolVLM-style) model, tokenizer and processor into ``directory``
    (``hidden``: the language model's width over its 2 heads; vLLM's CPU attention has no
    head size 16, so a vLLM test takes 64)."""
    import torch
    from transformers import (
        Idefics3Config,
        Idefics3ForConditionalGeneration,
        Idefics3ImageProcessorPil,
        Idefics3Processor,
        Idefics3VisionConfig,
    )

    tokenizer = _tokenizer(
        IDEFICS3_SPECIALS,
        "<end_of_utterance>",
        image_token="<image>",
        fake_image_token="<fake_token_around_image>",
        global_image_token="<global-img>",
    )
    vision = Idefics3VisionConfig(
        hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2, image_size=32, patch_size=8
    )
    config = Idefics3Config(
        vision_config=vision,
        text_config=_llama(tokenizer, hidden),
        image_token_id=tokenizer.convert_tokens_to_ids("<image>"),
        scale_factor=2,
        # taken from **kwargs in Idefics3Config.__post_init__, so not in the typed signature
        pad_token_id=tokenizer.pad_token_id,  # type: ignore[call-arg]
    )
    torch.manual_seed(seed)
    model = Idefics3ForConditionalGeneration(config)
    images = Idefics3ImageProcessorPil(
        do_image_splitting=False, size={"longest_edge": 32}, max_image_size={"longest_edge": 32}
    )
    processor = Idefics3Processor(
        image_processor=images, tokenizer=tokenizer, image_seq_len=4, chat_template=IDEFICS3_TEMPLATE
    )  # (32 / 8)^2 patches, pixel-shuffled by 2: 4 image tokens
    return _save(model, processor, tokenizer, directory)
