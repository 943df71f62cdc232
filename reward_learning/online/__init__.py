"""Online preference-based RL: PEBBLE (Lee et al. 2021), optionally with MCP mixup, from an offline
reward run or from scratch; a training stage of its own, so it lives beside the offline trainer whose
``Trainer.fit`` its reward updates call.

``reward_learning.online.finetune.finetune(FinetuneConfig(...), out)`` runs it; ``pebble-finetune``
(``reward_learning.online.cli``) is its command line; ``python -m reward_learning.online.curve``
overlays the curves of several runs (docs/pebble.md)."""
