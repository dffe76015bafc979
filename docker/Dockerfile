# The SITL vehicle in a container: `docker build -f docker/Dockerfile -t ppg-sitl .`
# then `docker run --rm -it --network host ppg-sitl` (QGroundControl on the host
# sees it on UDP 14550).  Extra arguments go to `ppg-sitl run`.
FROM python:3.11-slim
WORKDIR /opt/ppg-sitl
COPY pyproject.toml README.md ./
COPY ppg_sitl ./ppg_sitl
COPY autopilot ./autopilot
COPY missions ./missions
RUN pip install --no-cache-dir . && ppg-sitl trim >/dev/null
ENTRYPOINT ["ppg-sitl", "run"]
