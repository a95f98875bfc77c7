// drystack view: the structure of a plan in 3-D, one placement at a time (see view/__init__.py).
// Coordinates are the plan's: metres, z up.

export async function start(data, THREE, { OrbitControls }) {
  const container = document.getElementById("view");
  const slider = document.getElementById("slider");
  const status = document.getElementById("status");
  const info = document.getElementById("info");
  const steps = data.steps;

  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  container.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0xeef0f2);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8070, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 2.0);
  sun.position.set(0.6, -1.0, 1.4);
  scene.add(sun);

  // The stones, world coordinates, coloured by course; hidden until their step.
  const q = data.quantum_m;
  const lo = new THREE.Vector3(Infinity, Infinity, Infinity);
  const hi = new THREE.Vector3(-Infinity, -Infinity, -Infinity);
  const meshes = steps.map((s) => {
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.BufferAttribute(Float32Array.from(s.v, (x) => x * q), 3));
    geometry.setIndex(s.f);
    geometry.computeBoundingBox();
    lo.min(geometry.boundingBox.min);
    hi.max(geometry.boundingBox.max);
    const colour = new THREE.Color(data.colours[s.course % data.colours.length]);
    const material = new THREE.MeshStandardMaterial({ color: colour, flatShading: true, roughness: 0.9, metalness: 0.0 });
    const mesh = new THREE.Mesh(geometry, material);
    mesh.userData = { colour };
    mesh.visible = false;
    scene.add(mesh);
    return mesh;
  });
  const centre = lo.clone().add(hi).multiplyScalar(0.5);
  const size = Math.max(hi.x - lo.x, hi.y - lo.y, hi.z - lo.z, 0.05);

  const ground = new THREE.Mesh(
    new THREE.PlaneGeometry(size * 3, size * 3),
    new THREE.MeshStandardMaterial({ color: 0xc8c8c4, roughness: 1.0 }),
  );
  ground.position.set(centre.x, centre.y, -0.0005);
  scene.add(ground);
  const grid = new THREE.GridHelper(size * 3, 30, 0x999999, 0xb5b5b0);
  grid.rotation.x = Math.PI / 2; // GridHelper lies in x-z; the plan's ground is x-y
  grid.position.set(centre.x, centre.y, 0.0);
  scene.add(grid);

  const camera = new THREE.PerspectiveCamera(40, 1, size / 100, size * 50);
  camera.up.set(0, 0, 1);
  camera.position.set(centre.x + 0.3 * size, centre.y - 1.15 * size, centre.z + 0.55 * size);
  const controls = new OrbitControls(camera, renderer.domElement);
  // aim a little left of the middle so that the panel in the top left hides less of it
  controls.target.copy(new THREE.Vector3(centre.x - 0.08 * size, centre.y, centre.z + 0.05 * size));
  controls.update();

  const render = () => renderer.render(scene, camera);
  const resize = () => {
    const w = container.clientWidth || 1;
    const h = container.clientHeight || 1;
    renderer.setSize(w, h);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    render();
  };
  window.addEventListener("resize", resize);
  controls.addEventListener("change", render);

  const row = (k, v) => `<tr><td class="k">${k}</td><td>${v}</td></tr>`;
  const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
  const courses = data.stones_per_course;
  document.getElementById("summary").textContent =
    `${data.target.type || "structure"}: ${steps.length} stones, courses ${courses.join(" ")}` +
    (data.height_m ? `, height ${(data.height_m * 100).toFixed(1)} cm` : "");

  const show = (n) => {
    n = Math.max(0, Math.min(steps.length, n));
    slider.value = String(n);
    meshes.forEach((m, k) => {
      m.visible = k < n;
      // the stone of this step stands out; the ones before it are a little paler
      m.material.color.copy(m.userData.colour);
      if (k < n - 1) m.material.color.lerp(new THREE.Color(0xffffff), 0.15);
      m.material.emissive.setHex(k === n - 1 ? 0x332200 : 0x000000);
    });
    status.textContent = `step ${n} of ${steps.length}`;
    if (n === 0) {
      info.innerHTML = row("", "the bare ground: move the slider");
    } else {
      const s = steps[n - 1];
      const colour = data.colours[s.course % data.colours.length];
      const sizes = Object.entries(s.filter_sizes).map(([k, v]) => `${esc(k)} ${v}`).join(", ") || "-";
      info.innerHTML =
        row("stone", `<span id="swatch" style="background:${colour}"></span>${esc(s.stone)}`) +
        row("course", s.course + 1) +
        row("role", esc(s.role)) +
        row("set sizes", sizes) +
        row("trial", s.trial) +
        row("candidates", s.candidates) +
        row("position", s.position_m.map((x) => x.toFixed(3)).join(", ") + " m");
    }
    history.replaceState(null, "", `#step=${n}`);
    render();
  };

  slider.max = String(steps.length);
  slider.addEventListener("input", () => show(Number(slider.value)));
  document.getElementById("prev").addEventListener("click", () => show(Number(slider.value) - 1));
  document.getElementById("next").addEventListener("click", () => show(Number(slider.value) + 1));
  window.addEventListener("keydown", (e) => {
    if (e.target === slider) return; // the focused slider steps itself (and fires "input")
    if (e.key === "ArrowLeft") show(Number(slider.value) - 1);
    if (e.key === "ArrowRight") show(Number(slider.value) + 1);
  });
  const fromHash = () => {
    const m = /step=(\d+|last)/.exec(location.hash);
    return m ? (m[1] === "last" ? steps.length : Number(m[1])) : steps.length;
  };
  window.addEventListener("hashchange", () => show(fromHash()));
  resize();
  show(fromHash());
  document.body.dataset.ready = "1";
}
