"""The HDF5 preference-dataset format, version 1 (documented in docs/format.md).

Layout::

    /                 attrs: schema_version, package_version, env, env_id, domain, obs_keys, obs_dim,
                      act_dim, segment_length, episode_length, teacher, annotators, crowd_mode,
                      n_skipped, seed, seeds, query_selection, source, command, ...
    /pool/            the segment pool, episodes stored once (an episode store, below)
    /heldout/         full held-out episodes that no pair touches (an episode store)
    /segments/episode (M,) int64   episode index into /pool
    /segments/start   (M,) int64   first step of the segment inside its episode
    /pairs/seg        (N, 2) int64 segment indices (first, second)
    /pairs/label      (N, 2) float32 label distribution, [:, 1] = P(second preferred)
    /pairs/oracle_label (N, 2) float32
    /pairs/corrupted  (N,) bool
    /pairs/annotator  (N,) int32   index into the ``annotators`` attribute
    /queries/seg      (Q, 2) int64 optional: queries for people to label (docs/format.md, "Optional parts for labelling by hand")

An episode store holds ``obs`` (S, obs_dim) float32, ``act`` (S, act_dim) float32, ``reward`` (S,)
float32, ``offsets`` (E + 1,) int64, ``source_policy`` (E,) str, ``source_seed`` (E,) int64, and
optionally ``success`` (S,) bool and ``physics`` (S, P) float64 (attrs: physics layout).

The format in parts: ``schema`` (name, version, attribute encoding), ``pairs`` (``PairTable``),
``write`` (``write_dataset``), ``read`` (``PreferenceDataset``, ``load``) and ``checks`` (every check of
a file or of what is written, the reader's and ``prefdata validate``'s alike).
"""

from prefdata.format.checks import attribute_problems, check_labels, link_problems, structure_problems
from prefdata.format.pairs import PairTable
from prefdata.format.read import PreferenceDataset, file_hash, load, read_episode_store
from prefdata.format.schema import FORMAT_NAME, SCHEMA_VERSION, decode_attr
from prefdata.format.write import write_dataset, write_episode_store

__all__ = ["FORMAT_NAME", "SCHEMA_VERSION", "PairTable", "PreferenceDataset", "attribute_problems", "check_labels",
           "decode_attr", "file_hash", "link_problems", "load", "read_episode_store", "structure_problems",
           "write_dataset", "write_episode_store"]
