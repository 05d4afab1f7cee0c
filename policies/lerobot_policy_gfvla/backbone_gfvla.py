"""The one transformer backbone (LLaMA family) with a LoRA adapter per head.

`backbone=None` builds a small `LlamaConfig` in code (random weights, nothing downloaded); a name or folder is loaded
with `AutoModelForCausalLM.from_pretrained`, and a backbone that cannot be loaded is an error, never random weights.
"""

from __future__ import annotations

import torch
from torch import nn

from lerobot_policy_gfvla import byte_tokens
from lerobot_policy_gfvla.configuration_gfvla import GfvlaConfig
from lerobot_policy_gfvla.errors import GfvlaPolicyError

PLAN_ADAPTER = "plan"
ACTION_ADAPTER = "action"
SHARED_ADAPTER = "shared"


def adapter_names(config: GfvlaConfig) -> tuple[str, ...]:
    return (PLAN_ADAPTER, ACTION_ADAPTER) if config.dual_head else (SHARED_ADAPTER,)


def _load_pretrained(name: str):
    from transformers import AutoModelForCausalLM

    try:
        return AutoModelForCausalLM.from_pretrained(name)
    except (OSError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise GfvlaPolicyError(
            f"--policy.backbone={name!r} cannot be loaded ({first}); pass a local folder with "
            "its config.json and weights (offline: HF_HUB_OFFLINE=1 needs it cached), or leave "
            "--policy.backbone unset for the in-code backbone"
        ) from None


def _in_code(config: GfvlaConfig):
    from transformers import LlamaConfig, LlamaForCausalLM

    return LlamaForCausalLM(
        LlamaConfig(
            vocab_size=byte_tokens.VOCAB_SIZE,
            hidden_size=config.hidden_size,
            intermediate_size=config.intermediate_size,
            num_hidden_layers=config.num_hidden_layers,
            num_attention_heads=config.num_attention_heads,
            num_key_value_heads=config.num_attention_heads,
            max_position_embeddings=4096,
            tie_word_embeddings=False,
            pad_token_id=byte_tokens.PAD_ID,
            bos_token_id=byte_tokens.PLAN_START_ID,
            eos_token_id=byte_tokens.EOS_ID,
        )
    )


class Backbone(nn.Module):
    """The causal LM wrapped by peft, with the adapter switch that keeps every adapter in the optimizer."""

    def __init__(self, config: GfvlaConfig):
        super().__init__()
        from peft import LoraConfig, get_peft_model

        lm = _in_code(config) if config.backbone is None else _load_pretrained(config.backbone)
        vocab = lm.get_input_embeddings().num_embeddings
        if vocab < byte_tokens.VOCAB_SIZE:
            raise GfvlaPolicyError(
                f"--policy.backbone={config.backbone!r} has a vocabulary of {vocab} tokens; the "
                f"byte tokenizer needs at least {byte_tokens.VOCAB_SIZE}"
            )
        self.hidden_size = int(lm.config.hidden_size)
        self.trains_base = config.trains_backbone
        names = adapter_names(config)

        def lora():
            return LoraConfig(
                r=config.lora_r,
                lora_alpha=config.lora_alpha,
                lora_dropout=config.lora_dropout,
                target_modules=list(config.lora_target_modules),
                bias="none",
            )

        self.lm = get_peft_model(lm, lora(), adapter_name=names[0])
        for name in names[1:]:
            self.lm.add_adapter(name, lora())
        self.active: str | None = None
        self.use(names[0])

    def use(self, adapter: str) -> None:
        """Activate one adapter. peft's set_adapter marks only the active adapter trainable, which would leave the
        other out of the optimizer (built once from requires_grad) and out of DDP's parameter set; so every LoRA
        parameter (and the base weights when they train) is marked trainable again. The inactive adapter just gets
        no gradient this step."""
        if adapter == self.active:
            return
        self.lm.set_adapter(adapter)
        for name, p in self.lm.named_parameters():
            p.requires_grad_(self.trains_base or "lora_" in name)
        self.active = adapter

    @property
    def decoder(self) -> nn.Module:
        return self.lm.base_model.model.get_decoder()

    def embed(self, ids: torch.Tensor) -> torch.Tensor:
        return self.lm.base_model.model.get_input_embeddings()(ids)

    def logits(self, hidden: torch.Tensor) -> torch.Tensor:
        return self.lm.base_model.model.get_output_embeddings()(hidden)

    def hidden(
        self,
        embeds: torch.Tensor,
        mask: torch.Tensor,
        position_ids: torch.Tensor | None = None,
        past_key_values=None,
        use_cache: bool = False,
    ):
        """Last hidden states (and the cache) of the decoder for `embeds` with a key mask (True = attend). Masked
        tokens may sit anywhere; positions count only unmasked tokens so padding does not shift them."""
        if position_ids is None:
            position_ids = (mask.long().cumsum(-1) - 1).clamp(min=0)
        out = self.decoder(
            inputs_embeds=embeds,
            attention_mask=mask.long(),
            position_ids=position_ids,
            past_key_values=past_key_values,
            use_cache=use_cache,
        )
        return out.last_hidden_state, out.past_key_values
