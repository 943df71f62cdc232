"""Online preference-based RL: PEBBLE (Lee et al. 2021), optionally with MCP mixup, from an offline
reward run or from scratch. ``finetune(FinetuneConfig(...), out)`` runs it; ``pebble-finetune`` is
its command line (docs/pebble.md)."""

from eval.pebble.finetune import FinetuneConfig, finetune, preset

__all__ = ["FinetuneConfig", "finetune", "preset"]
