// The recording's H.264 stream decoded in Chromium with WebCodecs, as rerun's web viewer
// plays a VideoStream: every sample (Annex B, in time order) must come out as a frame of the
// camera's size, the first a keyframe, and the frames must show a picture (not a flat fill).
//   node tests/browser/h264.mjs SAMPLES.json WIDTH HEIGHT
// SAMPLES.json: [{"time_s", "keyframe", "bytes": [u8...]}], as the server's test writes it.
import { readFileSync } from "node:fs";
import { createServer } from "node:http";
import { fail, launch } from "./chromium.mjs";

const [file, width, height] = process.argv.slice(2);
if (!file || !width || !height) {
  console.error("usage: h264.mjs SAMPLES.json WIDTH HEIGHT");
  process.exit(2);
}
const samples = readFileSync(file);
// WebCodecs needs a secure context: a page from loopback is one.
const server = createServer((req, res) => {
  if (req.url === "/samples.json") res.end(samples);
  else res.end("<!doctype html><title>h264</title>");
});
await new Promise((ok) => server.listen(0, "127.0.0.1", ok));
const browser = await launch();
try {
  const page = await browser.newPage();
  await page.goto(`http://127.0.0.1:${server.address().port}/`);
  const result = await page.evaluate(async () => {
    const samples = await (await fetch("/samples.json")).json();
    if (!samples.length) return { error: "no samples" };
    // The codec string from the first SPS (NAL type 7): profile, constraints, level.
    const first = Uint8Array.from(samples[0].bytes);
    let codec = null;
    for (let i = 0; i + 7 < first.length; i++) {
      if (first[i] === 0 && first[i + 1] === 0 && first[i + 2] === 1 && (first[i + 3] & 0x1f) === 7) {
        codec = "avc1." + [first[i + 4], first[i + 5], first[i + 6]].map((b) => b.toString(16).padStart(2, "0")).join("");
        break;
      }
    }
    if (!codec) return { error: "the first sample has no SPS" };
    const support = await VideoDecoder.isConfigSupported({ codec });
    if (!support.supported) return { error: `${codec} is not supported` };
    const frames = [];
    let decodeError = null;
    const canvas = new OffscreenCanvas(32, 24);
    const g = canvas.getContext("2d", { willReadFrequently: true });
    const decoder = new VideoDecoder({
      output: (frame) => {
        // The picture's spread of grey levels, on a thumbnail.
        g.drawImage(frame, 0, 0, 32, 24);
        const d = g.getImageData(0, 0, 32, 24).data;
        let sum = 0;
        let sq = 0;
        for (let i = 0; i < d.length; i += 4) {
          const y = (d[i] + d[i + 1] + d[i + 2]) / 3;
          sum += y;
          sq += y * y;
        }
        const n = d.length / 4;
        frames.push({ w: frame.displayWidth, h: frame.displayHeight, sd: Math.sqrt(Math.max(0, sq / n - (sum / n) ** 2)) });
        frame.close();
      },
      error: (e) => (decodeError = e.message),
    });
    decoder.configure({ codec, optimizeForLatency: true });
    for (const s of samples) {
      decoder.decode(new EncodedVideoChunk({ type: s.keyframe ? "key" : "delta", timestamp: Math.round(s.time_s * 1e6), data: Uint8Array.from(s.bytes) }));
    }
    await decoder.flush().catch((e) => (decodeError = decodeError || e.message));
    return { codec, samples: samples.length, firstKey: samples[0].keyframe, frames, decodeError };
  });
  if (result.error) fail(result.error);
  if (result.decodeError) fail(`decoding ${result.codec}: ${result.decodeError}`);
  if (!result.firstKey) fail("the stream does not open with a keyframe");
  if (result.frames.length !== result.samples) fail(`${result.frames.length} frames from ${result.samples} samples`);
  const wrong = result.frames.find((f) => f.w !== Number(width) || f.h !== Number(height));
  if (wrong) fail(`a ${wrong.w}x${wrong.h} frame from a ${width}x${height} camera`);
  const flat = result.frames.filter((f) => f.sd < 5).length;
  if (flat) fail(`${flat} of ${result.frames.length} frames are a flat fill`);
  console.log(`h264 test: ok (${result.codec}: ${result.frames.length} of ${result.samples} samples decoded, ${width}x${height})`);
} finally {
  await browser.close();
  server.close();
}
