// A VRM animation as three-vrm reads it (VRMAnimationLoaderPlugin), for the cross-tool tests.
// usage: node three_vrm_animation.mjs FILE.vrma
// prints {"duration": s, "restHipsPosition": [x, y, z], "rotation": {bone: {"times": [...],
// "values": [[x, y, z, w], ...]}}, "translation": {"hips": {...}}}: the humanoid tracks in
// three-vrm's normalized form (relative to the file's rest pose).
import fs from "node:fs";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";
import { VRMAnimationLoaderPlugin } from "@pixiv/three-vrm-animation";

const data = fs.readFileSync(process.argv[2]);
const buffer = data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
const loader = new GLTFLoader();
loader.register((parser) => new VRMAnimationLoaderPlugin(parser));

function chunks(track, width) {
  const values = [];
  for (let i = 0; i < track.values.length; i += width) values.push(Array.from(track.values.slice(i, i + width)));
  return { times: Array.from(track.times), values };
}

loader.parse(buffer, "", (gltf) => {
  const animations = gltf.userData.vrmAnimations;
  if (!animations || animations.length === 0) {
    console.error("no VRM animation in the file");
    process.exit(1);
  }
  const animation = animations[0];
  const rotation = {};
  for (const [bone, track] of animation.humanoidTracks.rotation) rotation[bone] = chunks(track, 4);
  const translation = {};
  for (const [bone, track] of animation.humanoidTracks.translation) translation[bone] = chunks(track, 3);
  console.log(JSON.stringify({ duration: animation.duration, restHipsPosition: animation.restHipsPosition.toArray(),
                               rotation, translation }));
}, (err) => { console.error(String(err)); process.exit(1); });
