// The board stand-in: MicroPython (WebAssembly port, from npm) runs a firmware bundle as a board would.
//
//   node standin.mjs --runtime DIR --bundle DIR --tty /dev/pts/N     run the bundle's main.py, its link
//                                                                    bridged to that tty
//   node standin.mjs --runtime DIR --bundle DIR --exec CODE ...      run each CODE instead, in order, each
//                                                                    a top-level call (prints to stdout)
//
// DIR of --runtime holds node_modules/@micropython/micropython-webassembly-pyscript (npm ci with
// tools/standin/package-lock.json). The bundle's files are copied into the runtime's file system at
// the same paths (/lib/firmware_py/*.mpy, /main.py, ...). The link is the device /dev/link: a read
// blocks on the tty through Node's fs until a byte is there, a write goes straight to it; end of file
// (the PC closed its side) reads as 0 bytes, which the target takes as the end.
// Exit status 1 with the Python error on stderr if the program raises.
import fs from "fs";
import path from "path";
import { pathToFileURL } from "url";

const args = { exec: [] };
for (let i = 2; i < process.argv.length; i += 2) {
  const key = process.argv[i].replace(/^--/, "");
  if (key === "exec") args.exec.push(process.argv[i + 1]);
  else args[key] = process.argv[i + 1];
}
const entry = path.join(args.runtime, "node_modules", "@micropython", "micropython-webassembly-pyscript",
                        "micropython.mjs");
const { loadMicroPython } = await import(pathToFileURL(entry).href);
const out = [];
const heap = Number(args.heap || 32) * 1024 * 1024;
const mp = await loadMicroPython({ heapsize: heap, stdout: (s) => out.push(s) });

function copyTree(dir, into) {
  for (const name of fs.readdirSync(dir)) {
    const src = path.join(dir, name);
    const dst = into + "/" + name;
    if (fs.statSync(src).isDirectory()) {
      try { mp.FS.mkdir(dst); } catch (e) { /* exists */ }
      copyTree(src, dst);
    } else {
      mp.FS.writeFile(dst, fs.readFileSync(src));
    }
  }
}
copyTree(args.bundle, "");

if (args.tty) {
  const fd = fs.openSync(args.tty, "r+");
  const rx = Buffer.alloc(4096);
  let have = 0;
  let at = 0;
  const dev = mp.FS.makedev(64, 0);
  mp.FS.registerDevice(dev, {
    open() {},
    close() {},
    read(stream, buffer, offset, length) {
      if (at === have) {
        try {
          have = fs.readSync(fd, rx, 0, rx.length, null);
        } catch (e) {
          if (e.code === "EIO") return 0;   // the pty's other side closed: end of file
          throw e;
        }
        at = 0;
        if (have === 0) return 0;
      }
      const n = Math.min(length, have - at);
      // The runtime hands its heap as an Int8Array: view the same bytes as a Uint8Array.
      rx.copy(new Uint8Array(buffer.buffer, buffer.byteOffset + offset, n), 0, at, at + n);
      at += n;
      return n;
    },
    write(stream, buffer, offset, length) {
      const bytes = new Uint8Array(buffer.buffer, buffer.byteOffset + offset, length);
      let done = 0;
      while (done < length) done += fs.writeSync(fd, bytes, done, length - done);
      return length;
    },
  });
  mp.FS.mkdev("/dev/link", dev);
}

try {
  // Separate calls: this port collects garbage only between them (it cannot scan its own C stack).
  for (const code of args.exec.length ? args.exec : ["import main"]) mp.runPython(code);
} catch (e) {
  process.stdout.write(out.join("\n"));
  process.stderr.write(`MicroPython ${e.type || e.name}: ${e.message}\n`);
  process.exit(1);
}
process.stdout.write(out.join("\n") + (out.length ? "\n" : ""));
