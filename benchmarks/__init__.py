"""Speed and memory measurements, each printing its figures; run them with `cogad bench`."""
