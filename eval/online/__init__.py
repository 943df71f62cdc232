"""Online preference-based RL: PEBBLE (Lee et al. 2021), optionally with MCP mixup, from an offline
reward run or from scratch. ``eval.online.finetune.finetune(FinetuneConfig(...), out)`` runs it;
``pebble-finetune`` (``eval.online.cli``) is its command line; ``python -m eval.online.curve`` overlays
the curves of several runs (docs/pebble.md)."""
