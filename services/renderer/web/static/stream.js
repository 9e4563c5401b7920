// The /ws stream: reconnects by itself with exponential back-off, tells when the signal is lost.
export class Stream {
  constructor(url, { onFrame, onSignal } = {}) {
    this.url = url; this.onFrame = onFrame || (() => {}); this.onSignal = onSignal || (() => {});
    this.backoff = 250; this.lastFrame = 0; this.signal = false; this.frames = 0;
    this.connect();
    setInterval(() => this.watch(), 250);
  }
  connect() {
    const ws = new WebSocket(this.url);
    this.ws = ws;
    ws.onmessage = (ev) => {
      let m;
      try { m = JSON.parse(ev.data); } catch { return; }
      if (m.type !== "blendshapes") return;
      this.lastFrame = performance.now(); this.frames += 1; this.backoff = 250;
      this.onFrame(m);
    };
    ws.onclose = () => {
      const wait = this.backoff;
      this.backoff = Math.min(this.backoff * 2, 5000);
      setTimeout(() => this.connect(), wait);
    };
    ws.onerror = () => ws.close();
  }
  watch() {
    const live = performance.now() - this.lastFrame < 1000;
    if (live !== this.signal) { this.signal = live; this.onSignal(live); }
  }
}

export function wsUrl(path = "/ws") {
  return `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}${path}`;
}
