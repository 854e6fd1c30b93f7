// Build the viewer and the /docs assets into the server's static folder (docs/viewer.md):
//
//   npm ci --prefix js && npm run build --prefix js          # from the repository root
//   node js/viewer/build.mjs [--out DIR]                     # DIR default: server/shadowmatch/server/static
//
// Writes DIR/viewer/ (index.html, viewer.js, viewer.css: MapLibre GL JS, pmtiles and @shadowmatch/tileformat
// bundled by esbuild; maplibre-gl-worker.mjs as MapLibre ships it), DIR/docs/ (Swagger UI from
// swagger-ui-dist) and DIR/build.json (package versions, the SHA-256 of every file). Reproducible: the same
// sources and lock file give the same bytes (no time stamps, no absolute paths; tests/server/test_viewer.py
// builds twice and compares).

import { createHash } from "node:crypto";
import { copyFileSync, existsSync, mkdirSync, readdirSync, readFileSync, rmSync, statSync, writeFileSync } from "node:fs";
import { dirname, join, relative, resolve, sep } from "node:path";
import { fileURLToPath } from "node:url";

import * as esbuild from "esbuild";

const here = dirname(fileURLToPath(import.meta.url));
const args = process.argv.slice(2);
const outArg = args.includes("--out") ? args[args.indexOf("--out") + 1] : null;
const out = resolve(outArg || join(here, "..", "..", "server", "shadowmatch", "server", "static"));

function pkgDir(name) {
  for (let d = here; ; d = dirname(d)) {
    const p = join(d, "node_modules", name);
    if (existsSync(join(p, "package.json"))) return p;
    if (dirname(d) === d) throw new Error(`package ${name} not found: run \`npm ci\` in js/`);
  }
}
const version = (name) => JSON.parse(readFileSync(join(pkgDir(name), "package.json"), "utf8")).version;

// only our own sub-folders are replaced, so DIR may hold other files
for (const sub of ["viewer", "docs"]) rmSync(join(out, sub), { recursive: true, force: true });
rmSync(join(out, "build.json"), { force: true });
mkdirSync(join(out, "viewer"), { recursive: true });
mkdirSync(join(out, "docs"), { recursive: true });

await esbuild.build({
  absWorkingDir: here,
  entryPoints: ["src/main.js"],
  bundle: true,
  format: "esm",
  platform: "browser",
  target: ["es2022"],
  minify: true,
  legalComments: "eof",
  sourcemap: false,
  charset: "utf8",
  outfile: join(out, "viewer", "viewer.js"), // the imported CSS goes to viewer.css beside it
  logLevel: "warning",
});

copyFileSync(join(here, "src", "index.html"), join(out, "viewer", "index.html"));
copyFileSync(join(pkgDir("maplibre-gl"), "dist", "maplibre-gl-worker.mjs"), join(out, "viewer", "maplibre-gl-worker.mjs"));
const swagger = pkgDir("swagger-ui-dist");
for (const f of ["swagger-ui-bundle.js", "swagger-ui.css", "favicon-32x32.png", "LICENSE"]) {
  copyFileSync(join(swagger, f), join(out, "docs", f));
}

function files(dir) {
  return readdirSync(dir).sort().flatMap((f) => {
    const p = join(dir, f);
    return statSync(p).isDirectory() ? files(p) : [p];
  });
}
const listed = [...files(join(out, "viewer")), ...files(join(out, "docs"))];
const build = {
  about: "written by js/viewer/build.mjs; served by shadowmatch serve under /static/ (docs/viewer.md)",
  packages: Object.fromEntries(["@shadowmatch/tileformat", "esbuild", "fzstd", "maplibre-gl", "pmtiles", "swagger-ui-dist"].map((n) => [n, version(n)])),
  files: Object.fromEntries(listed.map((p) => [relative(out, p).split(sep).join("/"),
    { bytes: statSync(p).size, sha256: createHash("sha256").update(readFileSync(p)).digest("hex") }])),
};
writeFileSync(join(out, "build.json"), JSON.stringify(build, null, 1) + "\n");
const total = Object.values(build.files).reduce((s, f) => s + f.bytes, 0);
const digest = createHash("sha256").update(JSON.stringify(build.files)).digest("hex").slice(0, 16);
console.log(`built ${listed.length} files, ${(total / 1e6).toFixed(2)} MB, into ${out} (content ${digest})`);
