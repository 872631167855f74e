// node client.js ws://HOST:PORT: the @foxglove/ws-protocol client against esp32emu --foxglove.
// Subscribes to every channel, collects 60 telemetry messages and a scene, publishes one good and
// one bad command on /esp32emu/command, prints a transcript on stderr and a JSON report as its
// last stdout line.
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const url = process.argv[2];
// foxglove-sdk names the foxglove.websocket.v1 messages "foxglove.sdk.v1"
const ws = new WebSocket(url, ["foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const decoder = new TextDecoder();
const topicOf = new Map();
const report = { topics: [], telemetry_t: [], telemetry: null, scene_ids: [], accepted: null, refused: null };
let commandChannel = null;
let phase = "collect";
const say = (...a) => console.error(...a);
setTimeout(() => { say("timed out in phase", phase); process.exit(3); }, 60000);

client.on("serverInfo", (info) => say("serverInfo", JSON.stringify(info)));
client.on("advertise", (channels) => {
  for (const c of channels) {
    report.topics.push(c.topic);
    topicOf.set(client.subscribe(c.id), c.topic);
    say("advertise", c.topic, c.encoding, c.schemaName, c.schemaEncoding);
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const topic = topicOf.get(subscriptionId);
  const body = JSON.parse(decoder.decode(data));
  if (topic === "/esp32emu/telemetry" && report.telemetry_t.length < 60) {
    report.telemetry_t.push(body.t);
    report.telemetry = body;
    if (report.telemetry_t.length === 1) say("telemetry", String(timestamp), JSON.stringify(body));
  } else if (topic === "/esp32emu/scene" && report.scene_ids.length === 0) {
    report.scene_ids = body.entities.map((e) => e.id);
    say("scene", JSON.stringify(body).slice(0, 400));
  }
  if (phase === "collect" && report.telemetry_t.length >= 60 && report.scene_ids.length > 0) {
    phase = "good";
    commandChannel = client.advertise({ topic: "/esp32emu/command", encoding: "json", schemaName: "esp32emu.Command" });
    const good = JSON.stringify({ cmd: "fault", name: "imu_noise" });
    say("publish", good);
    client.sendMessage(commandChannel, new TextEncoder().encode(good));
  }
});
client.on("status", (status) => {
  say("status", JSON.stringify(status));
  if (phase === "good") {
    report.accepted = status;
    phase = "bad";
    const bad = JSON.stringify({ cmd: "fault", name: "imu_melted" });
    say("publish", bad);
    client.sendMessage(commandChannel, new TextEncoder().encode(bad));
  } else if (phase === "bad") {
    report.refused = status;
    phase = "done";
    console.log(JSON.stringify(report));
    client.close();
    process.exit(0);
  }
});
client.on("error", (e) => { say("error", String(e)); process.exit(4); });
