# Quick start targets: each creates (or reuses) a virtual environment, installs torch first
# (CPU 2.13.0 unless TORCH_SPEC / TORCH_INDEX name another build) and then the project.
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
TORCH_INDEX ?=
DEMO_OUT ?= demo-out
# One torch thread: the demo's tiny network gains little from more, and threads that outnumber free
# cores spin against each other. One thread makes two runs on one machine agree exactly; other CPUs
# may give others (torch picks its kernels by CPU): the README lists the figures measured so far.
DEMO_THREADS ?= 1
BIN := $(VENV)/bin

.PHONY: demo test venv clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# Not -q: the first install (torch, then the extras; 1.8 GB in .venv) took about 5 minutes on a
# 2-core machine, and pip's own lines and download bars show that it is working.
$(VENV)/.installed: $(BIN)/python setup.cfg pyproject.toml
	@echo "make: installing $(TORCH_SPEC) and the project into $(VENV) (the first time takes minutes)"
	$(BIN)/python -m pip install "$(TORCH_SPEC)" $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(BIN)/python -m pip install -e ".[train,test,distributed,s3]"
	touch $@

venv: $(VENV)/.installed

demo: venv
	$(BIN)/dedge demo $(DEMO_OUT) --threads $(DEMO_THREADS)

# One BLAS/OpenMP thread per process: the suite runs many small torch ops and worker processes
# side by side, where extra threads only contend for the cores.
test: venv
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) $(DEMO_OUT)
