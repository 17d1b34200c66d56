"""`python -m lcsrl.bench` runs and writes its JSON (a tiny run: no timing claims here)."""

from __future__ import annotations

import json

from lcsrl import bench


def test_bench_writes_its_table_and_json(tmp_path, model_path, capsys):
    out = tmp_path / "bench.json"
    assert bench.main(["--rounds", "1", "--episodes", "1", "--vec-steps", "3", "--num-envs", "2",
                       "--model", str(model_path), "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["env"]["steps_per_variant"] == 20 and r["mpc"]["solves_per_variant"] == 20
    assert set(r["env"]["median_ms"]) == {"rust", "python_raw", "python_gym", "python_gym_make"}
    assert r["vec"]["median_env_steps_per_s"]["python_w2"] > 0
    table = capsys.readouterr().out
    assert "env.step Rust (ms)" in table and "Mpc.solve from Python (ms)" in table
