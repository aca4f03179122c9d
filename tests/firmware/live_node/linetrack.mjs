// Starts linetrack for the live view's tests: its output collected, its exit awaited, and the
// view's URL read from its standard error, from a whole line (the output comes in chunks: a
// partial one once gave ws://127.0.0.1 and a connection to port 80).
import { spawn } from "node:child_process";

export function startLinetrack(exe, args, env = process.env) {
  const child = spawn(exe, args, { stdio: ["ignore", "pipe", "pipe"], env });
  let stdout = "";
  let stderr = "";
  child.stdout.on("data", (d) => (stdout += d));
  child.stderr.on("data", (d) => (stderr += d));
  // "close", not "exit": the output is complete then (the counts are its last lines).
  const exited = new Promise((resolve) => child.on("close", (code) => resolve(code)));
  const url = new Promise((resolve, reject) => {
    child.stderr.on("data", () => {
      const m = /live view on (ws:\/\/\S+\/) \(/.exec(stderr);
      if (m) resolve(m[1]);
    });
    child.on("exit", () => reject(new Error("linetrack ended before its live view: " + stderr)));
  });
  url.catch(() => {}); // a run without the view never gives one: only awaiting it throws
  return { child, exited, url, stdout: () => stdout, stderr: () => stderr };
}
