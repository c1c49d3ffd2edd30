"""Speed and memory benchmarks: ``python -m bench.speed.<script> --help`` from the repository root."""
