"""Speed, memory and forecast measurements (cogad.benchmarks), each printing its figures beside a reference
measured in the same run; run them with `cogad bench`.

May import: everything in cogad but the CLI.
"""
