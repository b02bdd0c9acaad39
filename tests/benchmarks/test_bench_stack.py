"""The stack latency benchmark runs end to end and reports every stage it promises (a smoke test of
the measuring code; the figures themselves are in docs/benchmarks.md, never asserted on)."""
from cogad import shipped_checkpoint
from cogad.benchmarks.bench_stack import run


def test_stack_benchmark_reports_each_stage(tmp_path):
    md = tmp_path / "stack.md"
    figures = run(str(shipped_checkpoint()), scenes=("highway",), max_ticks=4, markdown=str(md))
    safe, raw = figures["cogad-safe"], figures["cogad-raw"]
    assert safe["ticks"] == raw["ticks"] == 4 and sum(safe["statuses"].values()) == 4
    for stage in ("network", "safety_inputs", "validate", "densify", "screen", "score", "controller", "tick"):
        assert safe["stages"][stage]["n"] == 4 and safe["stages"][stage]["median_ms"] > 0
    # a tick holds its stages: never shorter than the network pass inside it
    assert safe["stages"]["tick"]["median_ms"] >= safe["stages"]["network"]["median_ms"]
    assert "network" not in figures["constant-velocity"]["stages"]
    assert isinstance(figures["target_met"], bool) and "target p99 < 100 ms" in md.read_text()
