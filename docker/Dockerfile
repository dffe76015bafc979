# ppg-sitl in a container (see docker/README.md; NOT yet built on a Docker engine).
#   docker build -f docker/Dockerfile -t ppg-sitl .
#   docker run --rm --network host ppg-sitl                       # `ppg-sitl run`, GCS on host UDP 14550
#   docker run --rm ppg-sitl run --out host.docker.internal:14550  # bridge network (add-host below)
#   docker run --rm -v "$PWD/out:/out" ppg-sitl fly missions/box.plan --report /out/box
FROM python:3.11-slim

# The compiled-kernel cache lives in the image, for every user the container runs as, and is
# built for a generic x86-64 CPU so that it is valid on whatever CPU runs the container
# (numba keys its cache by the CPU name: a host-specific build would recompile on another host).
ENV NUMBA_CACHE_DIR=/opt/ppg-sitl/numba-cache \
    NUMBA_CPU_NAME=generic \
    MPLCONFIGDIR=/opt/ppg-sitl/mpl \
    MAVLINK20=1 \
    PYTHONUNBUFFERED=1
WORKDIR /opt/ppg-sitl
COPY pyproject.toml README.md ./
COPY ppg_sitl ./ppg_sitl
COPY autopilot ./autopilot
COPY missions ./missions
COPY docker/warm_cache.py ./docker/warm_cache.py
RUN pip install --no-cache-dir . \
 && python docker/warm_cache.py --strict \
 && chmod -R a+rwX /opt/ppg-sitl/numba-cache /opt/ppg-sitl/mpl
ENTRYPOINT ["ppg-sitl"]
CMD ["run"]
