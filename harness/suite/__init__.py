"""Suites: many flights from one command (`sampi suite`), the CI regression gate (`sampi gate`)
and the comparison of two runs or suites (`sampi compare`).

matrix (expansion and validation) -> executors (local warm pool or Ray) running worker.run_job
-> suite (results.jsonl, run folders) -> table, report; gate and compare read the same records.
"""
