// Run Python under real MicroPython (1.27, WebAssembly build) in node.
//   node run_micropython.mjs FILE_OR_DIR... -- CODE
// Every file given, and every .py file in a directory given, is copied to the root of MicroPython's file system,
// which is on its sys.path; CODE is then run. Its stdout is ours; a Python error exits 1.
import fs from "fs";
import path from "path";
import { createRequire } from "module";

const require = createRequire(import.meta.url);
const entry = require.resolve("@micropython/micropython-webassembly-pyscript",
                              { paths: [path.join(path.dirname(new URL(import.meta.url).pathname), "..", "..", ".node")] });
const { loadMicroPython } = await import(entry);

const argv = process.argv.slice(2);
const sep = argv.indexOf("--");
const sources = argv.slice(0, sep);
const code = argv.slice(sep + 1).join(" ");
const lines = [];
const mp = await loadMicroPython({ heapsize: 16 * 1024 * 1024, stdout: (l) => lines.push(l), stderr: (l) => process.stderr.write(l + "\n") });
for (const src of sources) {
  const files = fs.statSync(src).isDirectory() ? fs.readdirSync(src).filter((f) => f.endsWith(".py")).map((f) => path.join(src, f)) : [src];
  for (const f of files) mp.FS.writeFile("/" + path.basename(f), fs.readFileSync(f));
}
try {
  mp.runPython("import sys\nif '/' not in sys.path: sys.path.append('/')\n" + code);
} catch (e) {
  process.stdout.write(lines.join("\n") + "\n");
  process.stderr.write(String(e) + "\n");
  process.exit(1);
}
process.stdout.write(lines.join("\n") + (lines.length ? "\n" : ""));
