"""Grids of train-and-evaluate cells, run resumably on local worker processes or on Ray
(``reward-sweep``): the grid file, the cells, the engines and the report."""
