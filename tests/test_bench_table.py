"""make bench rewrites the README's timings table between its markers and keeps the rows it did not rerun,
each row with the date and machine it was measured on."""

from benchmarks import run_all


def test_the_table_is_rewritten_between_the_markers_only(tmp_path):
    readme = tmp_path / "README.md"
    old = "| `bench_terrain` whole run | 9.0 s | 2026-01-02, old box | `.venv/bin/python benchmarks/bench_terrain.py` |"
    readme.write_text("# x\n\nbefore\n<!-- timings: by make bench -->\n| what | figure | measured | command |\n"
                      "|---|---|---|---|\n" + old + "\n"
                      "| `bench_day` whole run | 1.0 s | 2026-01-02, old box | `.venv/bin/python benchmarks/bench_day.py` |\n"
                      "<!-- /timings -->\nafter\n")
    rows = run_all.rows_of("bench_day", 61.25, {"cold_s": 44.5, "same_ratio": 0.002, "recal_ratio": 0.093},
                           when="2026-12-24, test box")
    run_all.write_readme(rows, ["bench_day"], readme)
    text = readme.read_text()
    assert text.startswith("# x\n\nbefore\n<!-- timings: by make bench -->\n") and text.endswith("<!-- /timings -->\nafter\n")
    assert "| `bench_day` whole run | 61.2 s | 2026-12-24, test box |" in text
    assert "| cold sample day (A then B) | 44.5 s | 2026-12-24, test box |" in text
    assert "| replay after an MSCam change / cold | 9.3% |" in text and "1.0 s" not in text
    assert old in text  # not rerun: kept with its own date and machine
    assert text.count("<!-- timings") == 1 and text.count("<!-- /timings -->") == 1
