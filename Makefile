PYTHON ?= .venv/bin/python
FALLPLAN ?= .venv/bin/fallplan
DATA ?= out/room2

.PHONY: demo test bench bench-prediction bench-replan

demo:
	python3 quickstart.py demo

test:
	python3 quickstart.py test

bench:
	$(PYTHON) benchmarks/bench_fallrisk.py
	$(PYTHON) benchmarks/bench_gp.py
	$(PYTHON) benchmarks/bench_patient.py

$(DATA)/trajectories.npz:
	$(FALLPLAN) generate --room models/rooms/room2.yaml --pairs all --per-pair 20 --mode both \
		--seed 0 --workers 2 --out $(DATA)

bench-prediction: $(DATA)/trajectories.npz
	$(PYTHON) benchmarks/bench_prediction.py $(DATA)

$(DATA)-models/models.yaml: $(DATA)/trajectories.npz
	$(FALLPLAN) train $(DATA) --out $(DATA)-models

bench-replan: $(DATA)-models/models.yaml
	$(PYTHON) benchmarks/bench_replan.py $(DATA)-models
