# DNO Studio: `make run` runs the main job, `make test` runs the tests. Both set up .venv first.
PY := .venv/bin/python
DEBS := libegl1 libgl1 libgles2 libegl-mesa0 libgl1-mesa-dri xvfb

.PHONY: run test setup debs lint

.venv/.done: requirements.txt
	python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	touch .venv/.done

debs:
	@missing=$$(for p in $(DEBS); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	  else echo "missing Debian packages; run: sudo apt-get install -y $$missing"; exit 1; fi; \
	fi

setup: debs .venv/.done

run: setup
	$(PY) main.py $(ARGS)

test: setup
	$(PY) -m pytest tests

lint: setup
	$(PY) -m ruff check .
