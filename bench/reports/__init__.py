"""Reports written from results logs: a sweep's table and plots (``sweep``), the robustness
benchmark's ``docs/results.md`` (``robustness``), the online grids' curves (``online``)."""
