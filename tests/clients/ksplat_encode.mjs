import fs from 'fs';
import * as THREE from 'three';
import { PlyParser, SplatBufferGenerator } from '@mkkellogg/gaussian-splats-3d';
// Writes a .ksplat with GaussianSplats3D's own encoder (npm @mkkellogg/gaussian-splats-3d).
// Usage: node ksplat_encode.mjs IN.ply LEVEL OUT.ksplat [SH_DEGREE]; prints {"splats": N}.
const [src, level, dst, deg] = process.argv.slice(2);
const b = fs.readFileSync(src);
const ab = b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength);
const arr = PlyParser.parseToUncompressedSplatArray(ab, Number(deg ?? 0));
const gen = SplatBufferGenerator.getStandardGenerator(1, Number(level), 0, new THREE.Vector3());
const sb = gen.generateFromUncompressedSplatArray(arr);
fs.writeFileSync(dst, Buffer.from(sb.bufferData));
console.log(JSON.stringify({ splats: sb.getSplatCount ? sb.getSplatCount() : null }));
