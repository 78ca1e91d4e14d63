// Bundles src/ into ../python/cgp/studio/static/ (app.js + index.html + style.css). No network, no CDN.
import { build } from "esbuild";
import { copyFileSync, mkdirSync } from "node:fs";

const out = new URL("../python/cgp/studio/static/", import.meta.url).pathname;
mkdirSync(out, { recursive: true });
await build({
  entryPoints: ["src/main.js"],
  bundle: true,
  format: "esm",
  target: "es2020",
  minify: true,
  sourcemap: false,
  outfile: out + "app.js",
  logLevel: "warning",
});
for (const f of ["index.html", "style.css"]) copyFileSync("src/" + f, out + f);
console.log("built", out);
