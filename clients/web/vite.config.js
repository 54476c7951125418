import { resolve } from "node:path";
import { defineConfig } from "vite";

// Built into dist/, which the service serves at /. `npm run dev` proxies the API to a local
// `goalmotion serve` (GOALMOTION_API, default http://127.0.0.1:8000). gallery.html: the viewer
// alone, for the benchmark's gallery (bench/gallery.py).
export default defineConfig({
  base: "./",
  build: {
    outDir: "dist",
    emptyOutDir: true,
    chunkSizeWarningLimit: 1500,
    rollupOptions: {
      input: { main: resolve(import.meta.dirname, "index.html"), gallery: resolve(import.meta.dirname, "gallery.html") },
    },
  },
  server: {
    proxy: {
      "/v1": process.env.GOALMOTION_API || "http://127.0.0.1:8000",
      "/healthz": process.env.GOALMOTION_API || "http://127.0.0.1:8000",
    },
  },
});
