"""Human labelling: queries for people, a local web page to answer them, agreement between annotators.

``queries`` makes datasets of unlabelled pairs, ``render`` turns the stored physics state into clips,
``answers`` keeps each annotator's answers in an append-only log beside the dataset, ``server`` is
the web page, ``collect`` turns the answers into a labelled dataset and ``agreement`` measures how
far annotators (and the oracle) agree. The commands are in ``commands``; docs/annotate.md.
"""
