"""ropedyn.pipelines: what `ropedyn demo` and `ropedyn reproduce` run, as functions."""
