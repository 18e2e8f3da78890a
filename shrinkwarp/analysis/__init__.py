"""Post-processing of shrinkwarp runs: fragments, ensembles, distributions, scaling."""
