# One image for both processes of the SITL demo (docker/compose.yaml): `fcplant`, the
# simulated quadrotor behind its PX4-like autopilot, and `fcservice`, the flight-control
# service. Build context: the repository root (see .dockerignore), e.g.
#   docker build -f docker/Dockerfile -t fcservice .
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    NUMBA_CACHE_DIR=/home/fc/.cache/numba \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_ROOT_USER_ACTION=ignore

# The dependencies (and the build backend) come from pyproject.toml alone, in their own
# layer, so that editing the source does not download numpy, scipy and matplotlib again.
COPY pyproject.toml /src/pyproject.toml
RUN python -c "import tomllib; p = tomllib.load(open('/src/pyproject.toml', 'rb')); \
print('\n'.join(p['build-system']['requires'] + p['project']['dependencies']))" >/tmp/requirements.txt \
 && python -m pip install -r /tmp/requirements.txt \
 && rm /tmp/requirements.txt

COPY . /src
RUN python -m pip install --no-deps --no-build-isolation /src \
 && rm -rf /src \
 && useradd --create-home --uid 1000 --user-group --shell /usr/sbin/nologin fc \
 && install -d -o fc -g fc /home/fc/runs

# Flights write their run folders (tlog, metrics, report) under /home/fc/runs.
USER fc
WORKDIR /home/fc
# The numba kernels of the laws and the plant compiled here, once, by the user that runs them,
# into the cache folder each command keys for itself (plant/kernel_cache.py): a container's
# service and plant load them from there instead of compiling at start.
RUN python -m plant.warm_up \
 && python -c "from fcservice.cli import KERNEL_PACKAGES; from plant.kernel_cache import use_kernel_cache; \
use_kernel_cache(*KERNEL_PACKAGES); from fcservice.control.cascade import warm_up; warm_up()"
CMD ["fcservice", "--help"]
