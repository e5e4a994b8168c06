// Runs Khronos' gltf-validator (npm `gltf-validator`, its JS API) on one .glb/.gltf and prints
// every issue as JSON: {errors, warnings, messages: [[code, severity, pointer, message]]}.
import validator from 'gltf-validator';
import fs from 'fs';
import path from 'path';

const file = process.argv[2];
const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {
    maxIssues: 0,
    uri: path.basename(file),
    externalResourceFunction: (uri) =>
        Promise.resolve(new Uint8Array(fs.readFileSync(path.join(path.dirname(file), decodeURIComponent(uri))))),
});
const messages = report.issues.messages.map((m) => [m.code, m.severity, m.pointer ?? '', m.message]);
console.log(JSON.stringify({ errors: report.issues.numErrors, warnings: report.issues.numWarnings, messages }));
