# Convenience targets; each is the README command it names.
PY ?= python3

.PHONY: run test bench gui lint bundle bundle-test
run:      ## install and run the main job on the simulated rig
	$(PY) packaging/bootstrap.py run
test:     ## install and run the test suite
	$(PY) packaging/bootstrap.py test
bench:    ## install and run the benchmarks (writes docs/benchmarks.md sections)
	$(PY) packaging/bootstrap.py bench
gui:      ## install and start the application
	$(PY) packaging/bootstrap.py gui
bundle:   ## install PyInstaller, build dist/posemeter/ and its .tar.gz + .sha256 (docs/packaging.md)
	$(PY) packaging/bootstrap.py bundle
bundle-test: ## build the bundle in a temporary folder and run it from a clean environment (slow)
	$(PY) packaging/bootstrap.py bundle-test
lint:
	.venv/bin/ruff check .
