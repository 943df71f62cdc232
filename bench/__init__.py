"""bench: the benchmark's grids and their reports, built on ``eval``'s measurements.

- ``bench.grid``, ``bench.run``, ``bench.engine``, ``bench.data``, ``bench.cli`` (``reward-sweep``):
  a GRID.toml expanded into cells, run resumably on local worker processes or on Ray.
- ``bench.cells``: what one cell does (train and evaluate; the robustness benchmark's cell; an
  online fine-tuning run).
- ``bench.reports``: the tables and figures written from the committed results logs
  (``docs/results.md``, the online reports, a sweep's own table), their statistics from ``eval.stats``.
"""
