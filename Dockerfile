# The artifact as an image whose entry point is the `artifact` command:
#   docker build -t artifact .
#   docker run --rm -v "$PWD/results:/artifact/results" artifact reproduce-all --profile quick
# BASE_IMAGE is any Debian-like image; python3 is installed if it lacks one.
# TORCH_WHEELS: a folder in the build context holding the torch CPU wheel, for
# builds without access to download.pytorch.org (pip otherwise takes the CPU
# build from the PyTorch CPU index).
ARG BASE_IMAGE=python:3.11-slim-bookworm
FROM ${BASE_IMAGE}

ARG TORCH_WHEELS=docker/wheels
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
ARG CODE_VERSION=unknown

RUN if ! command -v python3 >/dev/null; then \
        apt-get update && apt-get install -y --no-install-recommends python3 python3-venv python3-pip ca-certificates \
        && rm -rf /var/lib/apt/lists/*; \
    fi
ENV VIRTUAL_ENV=/opt/venv PATH=/opt/venv/bin:$PATH \
    PYTHONWARNINGS=ignore::UserWarning:sapien._vulkan_tricks \
    WANDB_MODE=offline PIP_DISABLE_PIP_VERSION_CHECK=1 ARTIFACT_CODE_VERSION=${CODE_VERSION}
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

VOLUME ["/artifact/results"]
ENTRYPOINT ["artifact"]
CMD ["reproduce-all"]
