"""One conversion run: the options and the run spec every worker reads, the sources and their pre-scan, chunks
and their manifests, finishing (aggregation, validation, report), `gfvla enrich`, and the executors."""
