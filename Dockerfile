# The artifact as an image whose entry point is the `artifact` command:
#   docker build -t artifact .
#   docker run --rm -v "$PWD/results:/artifact/results:ro" -v "$PWD/runs:/artifact/runs" artifact reproduce-all --profile quick
# BASE_IMAGE is any Debian-like image with Python 3.11 (installed when it has none).
# TORCH_WHEELS: a folder in the build context holding the torch CPU wheel, for
# builds without access to download.pytorch.org (pip otherwise takes the CPU
# build from the PyTorch CPU index).
ARG BASE_IMAGE=python:3.11-slim-bookworm
FROM ${BASE_IMAGE}

ARG TORCH_WHEELS=docker/wheels
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu

# SAPIEN's library links libX11 even when nothing is rendered.
RUN apt-get update && apt-get install -y --no-install-recommends libx11-6 libgomp1 ca-certificates \
        $(command -v python3 >/dev/null || echo python3 python3-venv python3-pip) \
    && rm -rf /var/lib/apt/lists/*
# docker/certs/: extra CA certificates for networks that re-sign TLS (empty by default).
COPY docker/certs/ /etc/artifact-certs/
RUN if [ -s /etc/artifact-certs/ca-certificates.crt ]; then \
        printf '[global]\ncert = /etc/artifact-certs/ca-certificates.crt\n' > /etc/pip.conf; fi
ENV VIRTUAL_ENV=/opt/venv PATH=/opt/venv/bin:$PATH \
    PYTHONWARNINGS=ignore::UserWarning:sapien._vulkan_tricks \
    WANDB_MODE=offline PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python3 -m venv /opt/venv

WORKDIR /artifact
COPY ${TORCH_WHEELS}/ /tmp/wheels/
RUN pip install --no-cache-dir --find-links /tmp/wheels ${TORCH_INDEX:+--extra-index-url "$TORCH_INDEX"} torch==2.13.0 \
    && rm -rf /tmp/wheels
COPY pyproject.toml constraints.txt README.md ./
COPY envs ./envs
COPY recipes ./recipes
COPY artifact ./artifact
COPY docs ./docs
# Editable, so the report finds docs/ beside the code, as in a checkout.
RUN pip install --no-cache-dir -c constraints.txt -e .

# Last, so a new commit does not invalidate the heavy layers above.
ARG CODE_VERSION=unknown
# Unbuffered: `docker run` without a terminal shows each step's progress as it happens.
ENV ARTIFACT_CODE_VERSION=${CODE_VERSION} PYTHONUNBUFFERED=1

VOLUME ["/artifact/results", "/artifact/runs"]
ENTRYPOINT ["artifact"]
CMD ["reproduce-all"]
