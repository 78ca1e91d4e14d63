// Checks .glb files with the Khronos glTF validator and three.js's GLTFLoader (both from web/node_modules).
// Usage: node tests/node/check_glb.mjs file.glb ... -> one JSON line per file:
//   {"file", "errors", "warnings", "messages": [...], "three": {"meshes", "targets", "names", "tracks", "times"}}
import { readFileSync } from 'node:fs';
import { createRequire } from 'node:module';
import { fileURLToPath, pathToFileURL } from 'node:url';
import path from 'node:path';

const web = path.join(path.dirname(fileURLToPath(import.meta.url)), '..', '..', 'web');
const require = createRequire(path.join(web, 'package.json'));
const validator = require('gltf-validator');
const { GLTFLoader } = await import(pathToFileURL(path.join(web, 'node_modules', 'three', 'examples', 'jsm',
                                                           'loaders', 'GLTFLoader.js')).href);

for (const file of process.argv.slice(2)) {
  const bytes = new Uint8Array(readFileSync(file));
  const report = await validator.validateBytes(bytes, { maxIssues: 100 });
  const messages = report.issues.messages.filter((m) => m.severity <= 1).map((m) => `${m.code}: ${m.message}`);
  const buf = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
  const three = await new Promise((resolve) => {
    new GLTFLoader().parse(buf, '', (gltf) => {
      const meshes = [];
      gltf.scene.traverse((o) => { if (o.isMesh) meshes.push(o); });
      const m = meshes[0];
      const clip = gltf.animations[0];
      resolve({
        meshes: meshes.length,
        targets: m && m.morphTargetInfluences ? m.morphTargetInfluences.length : 0,
        names: m && m.morphTargetDictionary ? Object.keys(m.morphTargetDictionary) : [],
        tracks: clip ? clip.tracks.length : 0,
        times: clip ? Array.from(clip.tracks[0].times) : [],
      });
    }, (e) => resolve({ error: String(e) }));
  });
  console.log(JSON.stringify({ file, errors: report.issues.numErrors, warnings: report.issues.numWarnings, messages, three }));
}
