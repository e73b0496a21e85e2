# aogplan service: one container with SQLite in /data by default, or, with
# AOGPLAN_DATABASE_URL=postgresql+psycopg://..., any number of `aogplan serve` and
# `aogplan worker` containers sharing one PostgreSQL (deploy/compose.yaml, docs/deploy.md).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    AOGPLAN_DATA_DIR=/data \
    AOGPLAN_ENVIRONMENT=production

WORKDIR /app

# CPU build of torch first, from PyTorch's CPU index: the default index would pull CUDA.
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
RUN pip install --index-url "$TORCH_INDEX" torch==2.13.0

# A non-editable install: setup.py bundles templates/, static/ and migrations/ into the
# package (app/_bundled/), so the installed service needs nothing from this folder; it is
# removed afterwards to prove it.
COPY pyproject.toml setup.py MANIFEST.in README.md ./
COPY app ./app
COPY ml ./ml
COPY templates ./templates
COPY static ./static
COPY migrations ./migrations
RUN pip install . && cd / && rm -rf /app
WORKDIR /data

# /data: the SQLite file of a single-container install (mount a volume there:
# `docker run -v aogplan-data:/data ...`), or only a disposable cache of checkpoints and images
# when AOGPLAN_DATABASE_URL names PostgreSQL (deploy/compose.yaml). No VOLUME here, so that
# the cache-only containers of a PostgreSQL deployment get no anonymous volumes.
RUN useradd --create-home --uid 10001 aogplan \
    && mkdir -p /data && chown aogplan:aogplan /data
USER aogplan
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
  CMD python -c "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status == 200 else 1)"

# AOGPLAN_SECRET_KEY must be set (the service refuses a missing or placeholder secret
# outside development).
CMD ["aogplan", "serve", "--host", "0.0.0.0", "--port", "8000"]
