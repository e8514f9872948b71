// Keeps /redoc offline. ReDoc 2.x draws the Redocly logo from https://cdn.redoc.ly in its sidebar, with no
// option to leave it out: an <img> may not point at another host here (its src is dropped and an error
// event sent instead, on which ReDoc removes the logo). Loaded before the ReDoc bundle (routes/ui.py);
// the page's Content-Security-Policy blocks anything else that would leave the server.
"use strict";
(() => {
  const local = (v) => {
    const s = String(v);
    if (/^(data|blob):/i.test(s)) return true;
    try { return new URL(s, document.baseURI).origin === location.origin; } catch (e) { return false; }
  };
  const refuse = (img) => setTimeout(() => img.dispatchEvent(new Event("error")), 0);
  const src = Object.getOwnPropertyDescriptor(HTMLImageElement.prototype, "src");
  Object.defineProperty(HTMLImageElement.prototype, "src", {
    configurable: true, enumerable: src.enumerable, get: src.get,
    set(v) { if (local(v)) src.set.call(this, v); else refuse(this); },
  });
  const setAttribute = Element.prototype.setAttribute;
  Element.prototype.setAttribute = function (name, value) {
    if (this instanceof HTMLImageElement && /^(src|srcset)$/i.test(String(name)) && !local(String(value).split(/\s/)[0])) {
      refuse(this);
      return undefined;
    }
    return setAttribute.call(this, name, value);
  };
})();
