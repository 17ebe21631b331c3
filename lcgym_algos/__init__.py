"""lcgym_algos: offline learners (BC, DP and the language-critique variants) on lcgym datasets."""
