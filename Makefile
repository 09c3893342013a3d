PYTHON ?= .venv/bin/python
FALLPLAN ?= .venv/bin/fallplan
DATA ?= out/room2
BENCH ?= out/bench

# Run one benchmark with --json into $(BENCH)/NAME.json (the previous run's file kept as
# NAME.prev.json) and print its figures beside the previous run's.
define run_bench
	@mkdir -p $(BENCH)
	@if [ -f $(BENCH)/$(1).json ]; then mv $(BENCH)/$(1).json $(BENCH)/$(1).prev.json; fi
	$(PYTHON) benchmarks/$(1).py $(2) --json $(BENCH)/$(1).json
	@$(PYTHON) benchmarks/figures.py $(BENCH)/$(1).json $(BENCH)/$(1).prev.json
endef

.PHONY: demo test bench bench-prediction bench-replan bench-systems

demo:
	python3 quickstart.py demo

test:
	python3 quickstart.py test

bench:
	$(call run_bench,bench_fallrisk,)
	$(call run_bench,bench_gp,)
	$(call run_bench,bench_patient,)

$(DATA)/trajectories.npz:
	$(FALLPLAN) generate --room models/rooms/room2.yaml --pairs all --per-pair 20 --mode both \
		--seed 0 --workers 2 --out $(DATA)

bench-prediction: $(DATA)/trajectories.npz
	$(call run_bench,bench_prediction,$(DATA))

$(DATA)-models/models.yaml: $(DATA)/trajectories.npz
	$(FALLPLAN) train $(DATA) --out $(DATA)-models

bench-replan: $(DATA)-models/models.yaml
	$(call run_bench,bench_replan,$(DATA)-models)

bench-systems: $(DATA)-models/models.yaml
	$(call run_bench,bench_systems,$(DATA)-models)
