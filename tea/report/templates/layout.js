() => {
  const out = [], tables = [["#episodes-wrap", "#episodes"], ["#steps", "#step-table"]];
  for (const [boxSel, tableSel] of tables) {
    const box = document.querySelector(boxSel), table = document.querySelector(tableSel);
    if (!box || !table || !table.getClientRects().length) continue;
    const b = box.getBoundingClientRect();
    if (box.scrollWidth > box.clientWidth + 0.5)
      out.push({kind: "hidden column", where: tableSel, text: "table " + box.scrollWidth + " px in " + box.clientWidth});
    for (const th of table.querySelectorAll("thead th")) {
      const r = th.getBoundingClientRect();
      if (r.width < 1 || r.right > b.right + 0.5 || r.left < b.left - 0.5)
        out.push({kind: "hidden column", where: tableSel, text: th.textContent});
    }
    for (const c of table.querySelectorAll("th, td")) {
      if (c.scrollWidth > c.clientWidth + 0.5) out.push({kind: "clipped", where: tableSel, text: c.textContent.slice(0, 40)});
      const walk = document.createTreeWalker(c, NodeFilter.SHOW_TEXT);
      let top = null, prev = " ";
      for (let n = walk.nextNode(); n; n = walk.nextNode()) {
        const t = n.textContent;
        for (let i = 0; i < t.length; i++) {
          const rg = document.createRange(); rg.setStart(n, i); rg.setEnd(n, i + 1);
          const rs = rg.getClientRects(); if (!rs.length) continue;  // collapsed white space
          const y = rs[0].top + rs[0].height / 2;
          if (top !== null && Math.abs(y - top) > rs[0].height / 2 && prev !== " " && t[i] !== " ")
            out.push({kind: "broken word", where: tableSel, text: c.textContent.slice(0, 40)});
          top = y; prev = t[i];
        }
      }
    }
  }
  return out;
}
