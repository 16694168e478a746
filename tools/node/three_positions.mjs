// World joint positions per frame as three.js computes them, for the cross-tool tests.
// usage: node three_positions.mjs FILE.bvh|FILE.glb FPS [ANIMATION_INDEX]
// prints {"names": [...], "frames": [[[x, y, z] per joint] per frame], "animations": [names]}
import fs from "node:fs";
import * as THREE from "three";
import { BVHLoader } from "three/examples/jsm/loaders/BVHLoader.js";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";

const [path, fpsArg, indexArg] = process.argv.slice(2);
const fps = Number(fpsArg);

function sample(root, bones, clip) {
  const mixer = new THREE.AnimationMixer(root);
  const action = mixer.clipAction(clip);
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true;
  action.play();
  const count = Math.round(clip.duration * fps) + 1;
  const frames = [];
  const p = new THREE.Vector3();
  for (let f = 0; f < count; f++) {
    mixer.setTime(f / fps);
    root.updateMatrixWorld(true);
    frames.push(bones.map((b) => b.getWorldPosition(p).toArray()));
  }
  return frames;
}

if (path.toLowerCase().endsWith(".bvh")) {
  const result = new BVHLoader().parse(fs.readFileSync(path, "utf8"));
  const bones = result.skeleton.bones.filter((b) => !b.name.startsWith("ENDSITE"));
  const root = result.skeleton.bones[0];
  const frames = sample(root, bones, result.clip);
  console.log(JSON.stringify({ names: bones.map((b) => b.name), frames, animations: [result.clip.name] }));
} else {
  const data = fs.readFileSync(path);
  const buffer = data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
  new GLTFLoader().parse(buffer, "", (gltf) => {
    const bones = [];
    gltf.scene.traverse((o) => { if (o.isBone) bones.push(o); });
    const clip = gltf.animations[Number(indexArg || 0)];
    const frames = sample(gltf.scene, bones, clip);
    console.log(JSON.stringify({ names: bones.map((b) => b.name), frames, animations: gltf.animations.map((a) => a.name) }));
  }, (err) => { console.error(String(err)); process.exit(1); });
}
