// Screenshots of a Rerun recording in the Rerun web viewer, driven by headless Chromium through
// playwright-core. Started by tools/rrd_screenshots.sh (which serves the recording); see there.
//
// node rrd_screenshots.mjs URL OUT_DIR ACTION...
//   wait:SECONDS        wait (the wasm viewer compiles slowly under SwiftShader)
//   shot:NAME           save OUT_DIR/NAME.png
//   click:X,Y           egui needs mouse down and up ~250 ms apart
//   key:KEY             press a key (e.g. ArrowRight steps the time cursor)
import { chromium } from 'playwright-core';
import path from 'node:path';

const [url, outDir, ...actions] = process.argv.slice(2);
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  args: ['--no-sandbox', '--enable-unsafe-swiftshader', '--use-angle=swiftshader',
         '--disable-background-networking', '--disable-quic'],
});
const page = await browser.newPage({ viewport: { width: 1600, height: 1000 } });
page.on('pageerror', (e) => console.error('page error:', e.message));
await page.goto(url);
for (const a of actions) {
  const [op, arg] = [a.slice(0, a.indexOf(':')), a.slice(a.indexOf(':') + 1)];
  if (op === 'wait') {
    await page.waitForTimeout(Number(arg) * 1000);
  } else if (op === 'shot') {
    const file = path.join(outDir, `${arg}.png`);
    await page.screenshot({ path: file });
    console.log('wrote', file);
  } else if (op === 'click') {
    const [x, y] = arg.split(',').map(Number);
    await page.mouse.move(x, y);
    await page.mouse.down();
    await page.waitForTimeout(250);
    await page.mouse.up();
    await page.waitForTimeout(1500);
  } else if (op === 'key') {
    await page.keyboard.press(arg);
    await page.waitForTimeout(500);
  } else {
    throw new Error(`unknown action ${a}`);
  }
}
await browser.close();
