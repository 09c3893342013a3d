PYTHON ?= .venv/bin/python

.PHONY: demo test bench

demo:
	python3 quickstart.py demo

test:
	python3 quickstart.py test

bench:
	$(PYTHON) benchmarks/bench_fallrisk.py
	$(PYTHON) benchmarks/bench_patient.py
