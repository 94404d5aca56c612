"""The paper's experiment: the sweep (groups, spec, cache, executors, tables), its statistics and its report."""
