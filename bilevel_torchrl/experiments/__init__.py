"""Helpers of the experiment scripts (seed grids of the inner learner, the bi-level runs'
``inner_init``): at the top of the package, beside ``config`` and ``factory``."""
