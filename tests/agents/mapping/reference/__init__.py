"""The mapping step as it was before issue 18's rewrite (full-grid passes every step).

Kept only as the oracle of the equality test (``test_mapping_equivalence.py``) and as the
baseline of ``bench/bench_mapping.py --reference``: the package's incremental code must
give bit-identical grids, islands, frontiers, value maps and selection probabilities.
"""
