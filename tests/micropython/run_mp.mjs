// Run Python source under MicroPython (WebAssembly port) with files preloaded into its filesystem.
// stdin: JSON {"files": [[path, base64], ...], "code": "..."}; stdout: what the program prints.
// Exit status 1 with the Python error on stderr if the program raises.
import { loadMicroPython } from "@micropython/micropython-webassembly-pyscript/micropython.mjs";
import fs from "fs";
import path from "path";

const job = JSON.parse(fs.readFileSync(0, "utf8"));
const out = [];
const mp = await loadMicroPython({ heapsize: 32 * 1024 * 1024, stdout: (s) => out.push(s) });
const made = new Set(["/"]);
for (const [file, b64] of job.files) {
  let dir = "";
  for (const part of path.posix.dirname(file).split("/").filter(Boolean)) {
    dir += "/" + part;
    if (!made.has(dir)) { try { mp.FS.mkdir(dir); } catch (e) { /* exists */ } made.add(dir); }
  }
  mp.FS.writeFile(file, Buffer.from(b64, "base64"));
}
try {
  mp.runPython(job.code);
} catch (e) {
  process.stdout.write(out.join("\n"));
  process.stderr.write(`MicroPython ${e.type || e.name}: ${e.message}\n`);
  process.exit(1);
}
process.stdout.write(out.join("\n") + "\n");
