// Validate glTF / GLB files with the Khronos glTF-Validator; prints one JSON object per file
// (one line each): {file, errors, warnings, infos, hints, messages}. Exit code 1 if any file
// has errors or warnings.
import { readFile } from "node:fs/promises";
import path from "node:path";
import validator from "gltf-validator";

let bad = false;
for (const file of process.argv.slice(2)) {
  const data = new Uint8Array(await readFile(file));
  const report = await validator.validateBytes(data, {
    uri: path.basename(file),
    maxIssues: 100,
    externalResourceFunction: () => Promise.reject(new Error("no external resources")),
  });
  const issues = report.issues;
  const out = {
    file,
    errors: issues.numErrors,
    warnings: issues.numWarnings,
    infos: issues.numInfos,
    hints: issues.numHints,
    messages: issues.messages.map((m) => ({ code: m.code, severity: m.severity, message: m.message, pointer: m.pointer })),
    info: report.info,
  };
  if (out.errors > 0 || out.warnings > 0) bad = true;
  console.log(JSON.stringify(out));
}
process.exit(bad ? 1 : 0);
