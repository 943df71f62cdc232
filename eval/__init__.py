"""eval: evaluation of learned rewards, and online PEBBLE fine-tuning (``eval.pebble``)."""
