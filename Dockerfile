# esp32emu in a container: the emulated ESP32-S3 BALANCE board serving its serial byte stream
# over TCP (pyserial socket://), for CI jobs and for Jetson software running in another
# container. A pty does not cross a container boundary, so TCP is the transport here.
#
#   docker build -t esp32emu .
#   docker run --rm -p 5555:5555 esp32emu                  # board on tcp 5555 (default CMD)
#   python -c "import serial; s = serial.serial_for_url('socket://localhost:5555'); print(s.readline())"
#   docker run --rm esp32emu scenario examples/checklist_arm_hold.toml --virtual
#
# Multi-stage: the wheel is built in a throwaway stage so the runtime image has no build tools.
# It compiles the board's hot path with mypyc (setup.py); ESP32EMU_MYPYC=1 fails the build rather
# than leave a pure-Python wheel if the compiler is missing. The runtime image needs no compiler.
FROM python:3.12-slim AS build
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY pyproject.toml setup.py README.md ./
COPY esp32emu ./esp32emu
RUN ESP32EMU_MYPYC=1 pip wheel --no-cache-dir --no-deps --wheel-dir /wheels .

FROM python:3.12-slim
LABEL org.opencontainers.image.title="esp32emu" \
      org.opencontainers.image.description="Emulator of the ESP32-S3 BALANCE board of a self-balancing robot"
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    ESP32EMU_CONTROL=/run/esp32emu/control.sock
COPY --from=build /wheels /wheels
# mcap: record .mcap files for Foxglove; matplotlib: `esp32emu plot` in the same image.
RUN pip install --no-cache-dir /wheels/*.whl "mcap>=1.1" "matplotlib>=3.7" && rm -rf /wheels \
    && useradd --create-home --uid 10001 --user-group --shell /usr/sbin/nologin esp32emu \
    && install -d -o esp32emu -g esp32emu /run/esp32emu /work /work/out
COPY --chown=esp32emu:esp32emu examples /work/examples
USER 10001:10001
WORKDIR /work
# A named volume mounted here starts as a copy of this directory, owned by the board's user.
VOLUME ["/work/out"]
EXPOSE 5555
# Healthy while the control socket answers a ping.
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s \
    CMD ["esp32emu", "ctl", "ping"]
ENTRYPOINT ["esp32emu"]
# Inside the container the board binds 0.0.0.0 because it was told to: the flag is explicit.
CMD ["--tcp", "0.0.0.0:5555", "--seed", "1"]
