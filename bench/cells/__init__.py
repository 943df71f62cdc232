"""The cell modules a grid's ``[sweep] cell`` names: each has ``resolve(params)`` and
``run(dataset, config, workdir)`` (``bench.grid.CellFunction``)."""
