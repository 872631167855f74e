# The board in one container, a Jetson-side client in another, talking over TCP
# (pyserial socket://board:5555, the same bytes the pty carries).
#
#   docker compose up --build --abort-on-container-exit --exit-code-from jetson
#
# The client here is examples/jetson_client.py (heartbeat, arm, drive, disarm); replace its
# command with your own software, pointed at socket://board:5555.
#
# The board records to a named volume, not a bind mount: the image runs as uid 10001, which
# cannot write a host directory such as ./out owned by you (the board would exit 2 and never
# become healthy). Copy the recording out afterwards:
#
#   docker compose cp board:/work/out/board.jsonl .
#
# To record into a host directory instead, run the board as your own uid:
#   user: "1000:1000"            # (id -u):(id -g)
#   volumes: ["./out:/work/out"]
services:
  board:
    build: .
    image: esp32emu
    command: ["--tcp", "0.0.0.0:5555", "--seed", "1", "--record", "/work/out/board.jsonl"]
    volumes:
      - recordings:/work/out
    expose:
      - "5555"
    healthcheck:
      test: ["CMD", "esp32emu", "ctl", "ping"]
      interval: 2s
      timeout: 3s
      retries: 10

  jetson:
    build: .                  # the same image as the board: python, pyserial and the example
    image: esp32emu
    depends_on:
      board:
        condition: service_healthy
    entrypoint: ["python", "/work/examples/jetson_client.py"]
    command: ["socket://board:5555", "--drive-s", "3"]

volumes:
  recordings: {}
