# Two commands set everything up on a fresh machine (Python 3.11):
#   make demo   create .venv, install, run the main job on its default
#   make test   create .venv, install every extra, run the test suite
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# The import contract ([tool.importlinter] in pyproject.toml): its full report only when a
# contract is broken, one line when all hold.
LINT_IMPORTS = @$(BIN)/lint-imports > $(VENV)/lint-imports.log 2>&1 \
	&& echo "import contract: every contract kept (lint-imports)" \
	|| { cat $(VENV)/lint-imports.log; exit 1; }

.PHONY: demo test test-fast lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml requirements.lock
	$(BIN)/python -m pip install --quiet -c requirements.lock -e '.[all,dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/ddouble demo

test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(LINT_IMPORTS)
	$(BIN)/python -m pytest

# The quick inner loop: every test not marked slow (no processes, sessions or training).
test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow"

bench: $(STAMP)
	$(BIN)/ddouble bench controller

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(LINT_IMPORTS)

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info

# --- collapsibility perception (issue 5) -------------------------------------------------
# `make model` reproduces the shipped models/default.* exactly (deterministic CPU training,
# one thread); `make perception-table` reproduces the four-model comparison in runs/perception.
# Datasets already collected are used as they are (their checksums are verified on load).
.PHONY: datasets selection-sets model perception-table perception-gap perception-ensemble \
        perception-seeds perception-threshold
RAND_TRIALS  ?= 160
RIGID_TRIALS ?= 60
DYN_TRIALS   ?= 40
SHIPPED      ?= cnn
# The reality-gap recipes (issue 13): the training sets of each, compared by
# `make perception-gap`; SHIPPED_RECIPE is the one chosen on the selection sets.
DATA_base      := data/randomized data/paper
DATA_rigid     := data/randomized data/paper data/rigid
DATA_dyn       := data/randomized data/paper data/randomized_dyn
DATA_rigid_dyn := data/randomized data/paper data/rigid data/randomized_dyn
DATA_rigid_wide := data/randomized data/paper data/rigid data/rigid_wide
# rigid_wide_cal: rigid_wide's data with the standing calibration (0.2-0.5 s, before walking).
DATA_rigid_wide_cal := $(DATA_rigid_wide)
OPTS_rigid_wide_cal := --calibrate 0.2 0.5
# rigid_wide_force / rigid_wide_fc: rigid_wide's data, the window also carrying the foot's
# force discrepancy (and the real foot's contact flag): a step down lands hard, soft ground
# gives way under a rising load.
DATA_rigid_wide_force := $(DATA_rigid_wide)
OPTS_rigid_wide_force := --extras force
DATA_rigid_wide_fc := $(DATA_rigid_wide)
OPTS_rigid_wide_fc := --extras force contact
# rigid_wide_more: rigid_wide's data and 160 more randomized trials (their own seed, 2).
DATA_rigid_wide_more := data/randomized data/randomized_b data/paper data/rigid data/rigid_wide
# rigid_wide_more_dyn: rigid_wide_more with 120 more rigid negatives (60 of each rigid
# protocol, seed 2) walked with randomized dynamics of the real robot (contact compliance,
# friction, motors, delay, noise): rigid ground whose contact differs from the double's,
# and rigid ground again 40 % of the trials, as in rigid_wide.
DATA_rigid_wide_more_dyn := $(DATA_rigid_wide_more) data/rigid_rdyn data/rigid_wide_rdyn
GAP_RECIPES    := base rigid dyn rigid_dyn rigid_wide rigid_wide_cal rigid_wide_force rigid_wide_fc \
                  rigid_wide_more rigid_wide_more_dyn
SHIPPED_RECIPE ?= rigid_wide_more_dyn
TRAIN_RECIPE := --epochs 24 --lr 1e-4 --seed 0 --patience 6 --threads 1 --loss l1 --json
TRAIN_MIXED  := --data data/randomized data/paper --epochs 12 --lr 1e-4 --seed 0 --patience 3 --threads 1 --json
TRAIN_SHIPPED := --data $(DATA_$(SHIPPED_RECIPE)) $(TRAIN_RECIPE) $(OPTS_$(SHIPPED_RECIPE))
TRAIN_PAPER  := --data data/paper --epochs 20 --lr 1e-4 --seed 0 --threads 1 --json
# Validation-only sets that choose between the recipes (seeds no training set uses).
SELECT := data/select/randomized data/select/randomized_dyn data/select/rigid data/select/rigid_dyn \
          data/select/rigid_wide

datasets: data/paper/manifest.json data/randomized/manifest.json \
          data/rigid/manifest.json data/randomized_dyn/manifest.json \
          data/rigid_wide/manifest.json data/randomized_b/manifest.json \
          data/rigid_rdyn/manifest.json data/rigid_wide_rdyn/manifest.json
selection-sets: $(addsuffix /manifest.json,$(SELECT))

# (re-run `ddouble collect` by hand to resume an interrupted collection)
data/paper/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol paper --out data/paper --json

data/randomized/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol randomized --trials $(RAND_TRIALS) --out data/randomized --json

data/rigid/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol rigid --trials $(RIGID_TRIALS) --seed 0 --out data/rigid --json

data/rigid_wide/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol rigid_wide --trials $(RIGID_TRIALS) --seed 0 --out data/rigid_wide --json

data/randomized_b/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol randomized --trials $(RAND_TRIALS) --seed 2 --out data/randomized_b --json

data/rigid_rdyn/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol rigid --randomize-dynamics --trials $(RIGID_TRIALS) --seed 2 --out data/rigid_rdyn --json

data/rigid_wide_rdyn/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol rigid_wide --randomize-dynamics --trials $(RIGID_TRIALS) --seed 2 --out data/rigid_wide_rdyn --json

data/randomized_dyn/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol randomized --randomize-dynamics --trials $(DYN_TRIALS) --seed 1 --out data/randomized_dyn --json

data/select/randomized/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol randomized --trials 12 --seed 101 --out data/select/randomized --json
data/select/randomized_dyn/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol randomized --randomize-dynamics --trials 12 --seed 102 --out data/select/randomized_dyn --json
data/select/rigid/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol rigid --trials 12 --seed 101 --out data/select/rigid --json
data/select/rigid_dyn/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol rigid --randomize-dynamics --trials 8 --seed 102 --out data/select/rigid_dyn --json
data/select/rigid_wide/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol rigid_wide --trials 12 --seed 103 --out data/select/rigid_wide --json

model: $(addsuffix /manifest.json,$(DATA_$(SHIPPED_RECIPE)))
	$(BIN)/ddouble train --model $(SHIPPED) $(TRAIN_SHIPPED) --out models/default.safetensors
	$(BIN)/ddouble evaluate --model models/default.safetensors --data data/paper --out models/eval/paper
	$(BIN)/ddouble evaluate --model models/default.safetensors --data data/randomized --out models/eval/randomized

# Every recipe trained the shipped way, chosen on the selection sets, judged on the
# held-out benchmark (collected on first use): runs/perception_gap/summary.json.
perception-gap: datasets selection-sets
	$(foreach r,$(GAP_RECIPES),$(BIN)/ddouble train --model $(SHIPPED) --data $(DATA_$(r)) \
	  $(TRAIN_RECIPE) $(OPTS_$(r)) --out runs/perception_gap/$(r).safetensors > /dev/null && ) true
	$(BIN)/ddouble benchmark perception --out runs/benchmark/perception --json > /dev/null
	$(BIN)/python tools/perception_gap.py --select $(SELECT) --out runs/perception_gap \
	  $(foreach r,$(GAP_RECIPES),--model $(r)=runs/perception_gap/$(r).safetensors)

# Seeds and an ensemble (issue 13): the shipped recipe trained again with seeds 1 and 2,
# the mean ensemble of the shipped model (seed 0) and those two, all four chosen between
# on the selection sets and judged on the benchmark: runs/perception_ensemble/summary.json.
# The rule, fixed before any figure: tools/perception_gap.py's (fewest safety errors, then
# the lowest soft MAE, then the shorter confirmation); the ensemble replaces the shipped
# model only if it is the one chosen. 109 min on 2 cores with data/randomized already there
# (the other collections ~72 min, each member 23-30 min on one core: `make -j2
# perception-ensemble` trains both at once), about 2.3 h from a fresh checkout; measured:
# models/eval/ensemble/summary.json (the ensemble was not chosen).
ENS := runs/perception_ensemble
$(ENS)/seed%.safetensors: $(addsuffix /manifest.json,$(DATA_$(SHIPPED_RECIPE)))
	$(BIN)/ddouble train --model $(SHIPPED) $(subst --seed 0,--seed $*,$(TRAIN_SHIPPED)) \
	  --out $@ > /dev/null
$(ENS)/ens3.safetensors: $(ENS)/seed1.safetensors $(ENS)/seed2.safetensors
	$(BIN)/ddouble ensemble --member models/default.safetensors \
	  $(addprefix --member ,$^) --out $@ --json > /dev/null
perception-ensemble: $(ENS)/ens3.safetensors selection-sets
	$(BIN)/ddouble benchmark perception --out runs/benchmark/perception --json > /dev/null
	$(BIN)/python tools/perception_gap.py --select $(SELECT) --out $(ENS) \
	  --model seed0=models/default.safetensors --model seed1=$(ENS)/seed1.safetensors \
	  --model seed2=$(ENS)/seed2.safetensors --model ens3=$(ENS)/ens3.safetensors

# Recipes on several seeds (issue 13): one seed's figures are one draw from a spread as large
# as the differences between recipes, so each recipe of SEED_RECIPES is trained with every
# seed of SEEDS and chosen on its mean over them (tools/perception_gap.py's rule, applied to
# RECIPE@SEED models; within the chosen recipe its best seed on the selection sets), judged on
# the benchmark per seed and as the recipe's mean: runs/perception_seeds/summary.json.
# Each checkpoint is one `ddouble train` of 23-34 min on one core (`make -j2` runs two);
# measured: models/eval/seeds/summary.json (the shipped recipe and seed chosen again).
SEED_RECIPES ?= rigid_wide rigid_wide_more rigid_wide_more_dyn
SEEDS        ?= 0 1 2
PS := runs/perception_seeds
.SECONDEXPANSION:
$(PS)/%.safetensors: $$(addsuffix /manifest.json,$$(DATA_$$(firstword $$(subst -seed, ,$$*))))
	$(BIN)/ddouble train --model $(SHIPPED) --data $(DATA_$(firstword $(subst -seed, ,$*))) \
	  $(subst --seed 0,--seed $(lastword $(subst -seed, ,$*)),$(TRAIN_RECIPE)) \
	  $(OPTS_$(firstword $(subst -seed, ,$*))) --out $@ > /dev/null
perception-seeds: $(foreach r,$(SEED_RECIPES),$(foreach s,$(SEEDS),$(PS)/$(r)-seed$(s).safetensors)) \
                  selection-sets
	$(BIN)/ddouble benchmark perception --out runs/benchmark/perception --json > /dev/null
	$(BIN)/python tools/perception_gap.py --select $(SELECT) --out $(PS) \
	  $(foreach r,$(SEED_RECIPES),$(foreach s,$(SEEDS),--model $(r)@$(s)=$(PS)/$(r)-seed$(s).safetensors))

# The reflex threshold on Ĉ (issue 13): every model of perception-seeds chosen again, with a
# sixth selection set of semi-collapsible tiles near the threshold (collected from a training
# protocol with a seed no training set uses) and reflex thresholds below the 0.2 of the
# events, by the same rule: runs/perception_threshold. Measured: models/eval/threshold; its
# choice (0.14 for 20 ms) was withdrawn, because this grid's floor was read off the
# benchmark (docs/perception_benchmark.md, "The reflex threshold on a sixth selection set").
SELECT_NEAR := $(SELECT) data/select/semi_threshold
data/select/semi_threshold/manifest.json: | $(STAMP)
	$(BIN)/ddouble collect --protocol semi_threshold --trials 16 --seed 104 --out data/select/semi_threshold --json
perception-threshold: $(foreach r,$(SEED_RECIPES),$(foreach s,$(SEEDS),$(PS)/$(r)-seed$(s).safetensors)) \
                      selection-sets data/select/semi_threshold/manifest.json
	$(BIN)/ddouble benchmark perception --out runs/benchmark/perception --json > /dev/null
	$(BIN)/python tools/perception_gap.py --select $(SELECT_NEAR) --out runs/perception_threshold \
	  --reflex-thresholds 0.14,0.16,0.18,0.2 \
	  $(foreach r,$(SEED_RECIPES),$(foreach s,$(SEEDS),--model $(r)@$(s)=$(PS)/$(r)-seed$(s).safetensors))

perception-table: data/paper/manifest.json data/randomized/manifest.json
	for m in cnn gru rnn tcn; do \
	  $(BIN)/ddouble train --model $$m $(TRAIN_MIXED) --out runs/perception/mixed/$$m.safetensors || exit 1; \
	  $(BIN)/ddouble train --model $$m $(TRAIN_PAPER) --out runs/perception/paper/$$m.safetensors || exit 1; \
	done
	for s in mixed paper; do for d in paper randomized; do \
	  $(BIN)/ddouble evaluate $(foreach m,cnn gru rnn tcn,--model runs/perception/$$s/$(m).safetensors) \
	    --data data/$$d --split-from runs/perception/mixed/cnn.safetensors \
	    --out runs/perception/$$s/eval_$$d || exit 1; \
	done; done
