# One image for every DQPID service: `dqpid service NAME ...`, `dqpid run ...`, `dqpid sim ...`.
#
#   docker build -t dqpid .                        # from PyPI, or from ./wheels if it has wheels
#   docker build -t dqpid --network none --build-arg WHEELS=wheelhouse .   # offline, ./wheelhouse
#
# A wheelhouse is used when the folder named by WHEELS (default `wheels`, relative to the build
# context) holds wheels: pip then installs with --no-index from it alone, so the build needs no
# network (`docker build --network none` works). Make one with
# `pip wheel -c constraints.txt --wheel-dir wheels .` on a machine with the same Python (3.11)
# and platform. Without one the package is built from the source in the context and its
# dependencies come from the package index, at the versions of constraints.txt (the lock `make`
# installs), so the image runs what the published figures were measured with. BASE is any image with python3 (>= 3.11) and its venv module.
ARG BASE=python:3.11-slim
FROM ${BASE}

ARG WHEELS=wheels
ENV VIRTUAL_ENV=/opt/dqpid/venv \
    PATH=/opt/dqpid/venv/bin:${PATH} \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1 \
    MPLBACKEND=Agg

COPY . /tmp/dqpid-src
# One layer: the venv, the package, the shipped scenarios; the copied context is removed.
RUN set -eu; \
    python3 -m venv "${VIRTUAL_ENV}"; \
    src=/tmp/dqpid-src; wheels="${src}/${WHEELS}"; \
    if ls "${wheels}"/*.whl >/dev/null 2>&1; then \
        target="${src}"; \
        if ls "${wheels}"/dqpid-*.whl >/dev/null 2>&1; then target=dqpid; fi; \
        pip install --no-index --find-links "${wheels}" "${target}"; \
    else \
        pip install -c "${src}/constraints.txt" "${src}"; \
    fi; \
    mkdir -p /opt/dqpid /runs; \
    cp -r "${src}/scenarios" /opt/dqpid/scenarios; \
    rm -rf "${src}"; \
    dqpid --help >/dev/null

WORKDIR /opt/dqpid
ENTRYPOINT ["dqpid"]
CMD ["--help"]
