// The page template of report.cpp: {{TITLE}} and {{DATA}} are replaced.
#pragma once

namespace opmloc::report_detail {

inline constexpr const char* kPage = R"PAGE(<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>{{TITLE}}</title>
<style>
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0;background:#f6f7f9;color:#1d232b}
header{padding:14px 22px;background:#1d2b3a;color:#fff}
header h1{margin:0;font-size:20px}
header p{margin:4px 0 0;font-size:13px;opacity:.85}
main{display:grid;grid-template-columns:minmax(480px,1.4fr) minmax(360px,1fr);gap:16px;padding:16px}
section{background:#fff;border-radius:8px;box-shadow:0 1px 3px rgba(0,0,0,.12);padding:12px}
h2{font-size:15px;margin:0 0 8px}
#view{width:100%;height:560px;display:block;background:#0f1720;border-radius:6px;cursor:grab}
.controls{font-size:13px;margin-top:8px;display:flex;flex-wrap:wrap;gap:12px;align-items:center}
.legend{font-size:12px;margin-top:6px;color:#444}
canvas.hist{width:100%;height:170px;display:block}
table{border-collapse:collapse;font-size:12px;width:100%}
th,td{padding:3px 6px;border-bottom:1px solid #e3e6ea;text-align:right}
th{position:sticky;top:0;background:#eef1f4}
td:first-child,th:first-child{text-align:left}
.tablewrap{max-height:420px;overflow:auto}
.bad{color:#b3261e;font-weight:600}
.kv td{text-align:left}
#diag{margin:16px 16px 0;background:#fff4f2;border-left:5px solid #b3261e;padding:10px 14px;border-radius:6px;font-size:13px}
#diag.clean{background:#f1f8f2;border-left-color:#2e7d32}
#diag h2{margin-bottom:6px}
#diag li{margin:2px 0}
#mismatch{display:none;margin:12px 16px 0;background:#fff8e1;border-left:5px solid #f9a825;padding:10px 14px;border-radius:6px;font-size:13px}
</style></head>
<body>
<header><h1>{{TITLE}}</h1><p id="subtitle"></p></header>
<div id="diag"><h2>Diagnostics</h2><ul id="diaglist"></ul></div>
<div id="mismatch"><b>Model mismatch:</b> the fit is statistically inconsistent with the model (chi&sup2; beyond its 99.9&nbsp;% quantile); the reported uncertainties are inflated to cover it. Consider <code>--calibrate gains</code> or <code>--calibrate full</code>.</div>
<main>
<section><h2>Helmet (drag to rotate, wheel to zoom)</h2>
<canvas id="view"></canvas>
<div class="controls">
<label><input type="checkbox" id="showNominal" checked> nominal</label>
<label><input type="checkbox" id="showEst" checked> estimated</label>
<label><input type="checkbox" id="showTruth" checked> true</label>
<label><input type="checkbox" id="showAxes" checked> axes</label>
<label><input type="checkbox" id="showEll" checked> ellipsoids</label>
<label><input type="checkbox" id="showErr" checked> error vectors</label>
<label>magnify <input type="range" id="mag" min="0" max="4" step="0.1" value="2"> <span id="magval"></span></label>
</div>
<div class="legend" id="legend"></div>
</section>
<section><h2>Summary</h2><table class="kv" id="summary"></table>
<h2 style="margin-top:14px" id="h1title"></h2><canvas class="hist" id="hist1"></canvas>
<h2 style="margin-top:10px" id="h2title"></h2><canvas class="hist" id="hist2"></canvas>
</section>
<section style="grid-column:1 / span 2"><h2>Sensors</h2><div class="tablewrap"><table id="sensors"></table></div></section>
</main>
<script id="opmloc-data" type="application/json">{{DATA}}</script>
<script>
(function(){
'use strict';
var errors=0;
window.addEventListener('error',function(){errors++;document.body.dataset.errors=errors;});
var D=JSON.parse(document.getElementById('opmloc-data').textContent);
var S=D.sensors, hasTruth=D.has_truth;
function fmt(x,d){return (x===null||x===undefined||!isFinite(x))?'–':x.toFixed(d);}
document.getElementById('subtitle').textContent=D.subtitle;
// Diagnostics (faults) first
var dl=document.getElementById('diaglist');
if(!D.diagnostics.length){document.getElementById('diag').className='clean';var li0=document.createElement('li');li0.textContent='No fault detected.';dl.appendChild(li0);}
D.diagnostics.forEach(function(d){var li=document.createElement('li');
 li.textContent=d.kind+': '+d.sensors.join(', ')+(d.coil!==undefined?' coil '+d.coil:'')+(d.axis!==undefined?' axis '+d.axis:'')+(d.repaired?' (repaired)':'')+' \u2014 '+d.evidence;dl.appendChild(li);});
if(D.mismatch)document.getElementById('mismatch').style.display='block';
// Summary table
var st=document.getElementById('summary');
D.summary.forEach(function(kv){var tr=document.createElement('tr');
 var a=document.createElement('td');a.textContent=kv[0];var b=document.createElement('td');b.textContent=kv[1];
 tr.appendChild(a);tr.appendChild(b);st.appendChild(tr);});
// Colour map: value in [0,1] -> blue..green..yellow..red
function cmap(t){t=Math.max(0,Math.min(1,t));var r,g,b;
 if(t<0.33){var u=t/0.33;r=30;g=Math.round(90+140*u);b=Math.round(220-120*u);}
 else if(t<0.66){var u2=(t-0.33)/0.33;r=Math.round(30+220*u2);g=230;b=Math.round(100-70*u2);}
 else{var u3=(t-0.66)/0.34;r=250;g=Math.round(230-180*u3);b=30;}
 return 'rgb('+r+','+g+','+b+')';}
var ok=S.filter(function(s){return s.status==='ok';});
var colourKey=hasTruth?'err_p':'std_p';
var cmax=Math.max.apply(null,ok.map(function(s){return s[colourKey]||0;}).concat([1e-12]));
document.getElementById('legend').textContent='Colour: '+(hasTruth?'position error':'position std')+
 ' from 0 (blue) to '+fmt(cmax*1e6,1)+' \u00b5m (red). Grey: nominal, white rings: true positions.';
// 3D view
var cv=document.getElementById('view'),ctx=cv.getContext('2d');
var yaw=0.6,pitch=-0.35,zoom=1.0;
var centre=[0,0,0];S.forEach(function(s){for(var k=0;k<3;k++)centre[k]+=s.nominal[k]/S.length;});
var extent=1e-9;S.forEach(function(s){var d=0;for(var k=0;k<3;k++)d+=Math.pow(s.nominal[k]-centre[k],2);extent=Math.max(extent,Math.sqrt(d));});
function rot(){var cy=Math.cos(yaw),sy=Math.sin(yaw),cp=Math.cos(pitch),sp=Math.sin(pitch);
 // rows: screen x, screen y (down), depth
 return [[cy,sy,0],[-sy*sp, cy*sp, -cp],[sy*cp,-cy*cp,-sp]];}
// Default magnification: the median uncertainty (3 sigma) shown at ~4% of the helmet size.
(function(){var v=ok.map(function(s){return s.std_p||0;}).filter(function(x){return x>0;}).sort(function(a,b){return a-b;});
 var med=v.length?v[Math.floor(v.length/2)]:extent*1e-3,L=Math.log10(0.04*extent/(3*med));
 var el=document.getElementById('mag');el.min=(L-2).toFixed(2);el.max=(L+2).toFixed(2);el.value=L.toFixed(2);})();
function mag(){return Math.pow(10,parseFloat(document.getElementById('mag').value));}
function draw(){
 var W=cv.clientWidth,H=cv.clientHeight;cv.width=W*devicePixelRatio;cv.height=H*devicePixelRatio;
 ctx.setTransform(devicePixelRatio,0,0,devicePixelRatio,0,0);
 ctx.fillStyle='#0f1720';ctx.fillRect(0,0,W,H);
 var R=rot(),sc=zoom*0.42*Math.min(W,H)/extent,M=mag();
 document.getElementById('magval').textContent='\u00d7'+fmt(M,0);
 function proj(p){var q=[p[0]-centre[0],p[1]-centre[1],p[2]-centre[2]];
  return [W/2+sc*(R[0][0]*q[0]+R[0][1]*q[1]+R[0][2]*q[2]),H/2+sc*(R[1][0]*q[0]+R[1][1]*q[1]+R[1][2]*q[2]),R[2][0]*q[0]+R[2][1]*q[1]+R[2][2]*q[2]];}
 var items=S.map(function(s){return {s:s,p:proj(s.status==='ok'?s.est:s.nominal)};});
 items.sort(function(a,b){return b.p[2]-a.p[2];});
 var on=function(id){return document.getElementById(id).checked;};
 items.forEach(function(it){var s=it.s,p=it.p;
  if(on('showNominal')){var n=proj(s.nominal);ctx.fillStyle='rgba(160,170,180,0.55)';ctx.beginPath();ctx.arc(n[0],n[1],2.2,0,6.2832);ctx.fill();}
  if(s.status!=='ok'){ctx.strokeStyle='#ff5050';ctx.lineWidth=2;ctx.beginPath();ctx.moveTo(p[0]-5,p[1]-5);ctx.lineTo(p[0]+5,p[1]+5);ctx.moveTo(p[0]+5,p[1]-5);ctx.lineTo(p[0]-5,p[1]+5);ctx.stroke();return;}
  if(on('showAxes')){var cols=['#e05555','#55c055','#5588ff'];for(var a=0;a<3;a++){var e=s.axes[a],L=0.08*extent;
   var q=proj([s.est[0]+L*e[0],s.est[1]+L*e[1],s.est[2]+L*e[2]]);ctx.strokeStyle=cols[a];ctx.lineWidth=1.2;ctx.beginPath();ctx.moveTo(p[0],p[1]);ctx.lineTo(q[0],q[1]);ctx.stroke();}}
  if(on('showEll')&&s.cov_pp){ // projected covariance, 3 sigma, magnified
   var C=s.cov_pp,A=[[0,0],[0,0]];
   for(var i=0;i<2;i++)for(var j=0;j<2;j++){var v=0;for(var k=0;k<3;k++)for(var l=0;l<3;l++)v+=R[i][k]*C[k*3+l]*R[j][l];A[i][j]=v;}
   var tr=A[0][0]+A[1][1],det=A[0][0]*A[1][1]-A[0][1]*A[1][0],disc=Math.sqrt(Math.max(0,tr*tr/4-det));
   var l1=tr/2+disc,l2=Math.max(0,tr/2-disc),ang=Math.atan2(l1-A[0][0],A[0][1]||1e-30);
   var r1=3*Math.sqrt(Math.max(0,l1))*M*sc,r2=3*Math.sqrt(l2)*M*sc;
   if(isFinite(r1)&&isFinite(r2)&&r1>0.3){ctx.strokeStyle='rgba(255,255,255,0.55)';ctx.lineWidth=1;ctx.beginPath();ctx.ellipse(p[0],p[1],Math.min(r1,200),Math.min(r2,200),isFinite(ang)?ang:0,0,6.2832);ctx.stroke();}}
  if(hasTruth&&s.truth_aligned){var t=s.truth_aligned,d=[t[0]-s.est[0],t[1]-s.est[1],t[2]-s.est[2]];
   if(on('showErr')){var q2=proj([s.est[0]+M*d[0],s.est[1]+M*d[1],s.est[2]+M*d[2]]);ctx.strokeStyle='#ffd166';ctx.lineWidth=1.5;ctx.beginPath();ctx.moveTo(p[0],p[1]);ctx.lineTo(q2[0],q2[1]);ctx.stroke();}
   if(on('showTruth')){var q3=proj(t);ctx.strokeStyle='#ffffff';ctx.lineWidth=1;ctx.beginPath();ctx.arc(q3[0],q3[1],5,0,6.2832);ctx.stroke();}}
  if(on('showEst')){ctx.fillStyle=cmap((s[colourKey]||0)/cmax);ctx.beginPath();ctx.arc(p[0],p[1],4.5,0,6.2832);ctx.fill();}
  if(s.faults&&s.faults.length){ctx.strokeStyle='#ff4fd8';ctx.lineWidth=2;ctx.beginPath();ctx.arc(p[0],p[1],8,0,6.2832);ctx.stroke();}
 });
 (D.head_coils||[]).forEach(function(h){var q=proj(h.p);ctx.fillStyle='#ff9f1c';ctx.beginPath();
  ctx.moveTo(q[0],q[1]-6);ctx.lineTo(q[0]+6,q[1]);ctx.lineTo(q[0],q[1]+6);ctx.lineTo(q[0]-6,q[1]);ctx.closePath();ctx.fill();
  ctx.fillStyle='#ffd8a8';ctx.font='11px sans-serif';ctx.fillText(h.label||h.id,q[0]+8,q[1]-6);});
 if(D.head_frame){var o=proj(D.head_frame.origin),hc=['#ff6b6b','#69db7c','#74c0fc'];
  for(var a=0;a<3;a++){var e=D.head_frame.axes[a],L2=0.35*extent,q=proj([D.head_frame.origin[0]+L2*e[0],D.head_frame.origin[1]+L2*e[1],D.head_frame.origin[2]+L2*e[2]]);
   ctx.strokeStyle=hc[a];ctx.lineWidth=2.5;ctx.beginPath();ctx.moveTo(o[0],o[1]);ctx.lineTo(q[0],q[1]);ctx.stroke();ctx.fillStyle=hc[a];ctx.fillText(['x','y','z'][a]+' (head)',q[0]+3,q[1]);}}
 ctx.fillStyle='#cfd6de';ctx.font='12px sans-serif';ctx.fillText('error vectors and ellipsoids (3\u03c3) magnified \u00d7'+fmt(M,0),10,H-10);
}
var drag=null;
cv.addEventListener('mousedown',function(e){drag=[e.clientX,e.clientY];cv.style.cursor='grabbing';});
window.addEventListener('mouseup',function(){drag=null;cv.style.cursor='grab';});
window.addEventListener('mousemove',function(e){if(!drag)return;yaw+=(e.clientX-drag[0])*0.01;pitch+=(e.clientY-drag[1])*0.01;
 pitch=Math.max(-1.55,Math.min(1.55,pitch));drag=[e.clientX,e.clientY];draw();});
cv.addEventListener('wheel',function(e){e.preventDefault();zoom*=Math.exp(-e.deltaY*0.001);draw();},{passive:false});
['showNominal','showEst','showTruth','showAxes','showEll','showErr','mag'].forEach(function(id){document.getElementById(id).addEventListener('input',draw);});
window.addEventListener('resize',draw);
// Histograms
function hist(id,values,unit,title){document.getElementById(id==='hist1'?'h1title':'h2title').textContent=title;
 var c=document.getElementById(id),W=c.clientWidth,H=c.clientHeight;c.width=W*devicePixelRatio;c.height=H*devicePixelRatio;
 var g=c.getContext('2d');g.setTransform(devicePixelRatio,0,0,devicePixelRatio,0,0);g.fillStyle='#fff';g.fillRect(0,0,W,H);
 if(!values.length){g.fillStyle='#666';g.fillText('no data',10,20);return;}
 var mx=Math.max.apply(null,values)*1.05||1,nb=Math.min(30,Math.max(6,Math.round(Math.sqrt(values.length)*2))),cnt=new Array(nb).fill(0);
 values.forEach(function(v){cnt[Math.min(nb-1,Math.floor(v/mx*nb))]++;});
 var cm=Math.max.apply(null,cnt),x0=36,y0=H-22,w=(W-x0-8)/nb;
 g.fillStyle='#4a78b5';for(var i=0;i<nb;i++){var h=(y0-8)*cnt[i]/cm;g.fillRect(x0+i*w+1,y0-h,w-2,h);}
 g.strokeStyle='#333';g.beginPath();g.moveTo(x0,8);g.lineTo(x0,y0);g.lineTo(W-8,y0);g.stroke();
 g.fillStyle='#333';g.font='11px sans-serif';g.fillText('0',x0-3,y0+14);g.fillText(fmt(mx,mx<10?2:1)+' '+unit,W-70,y0+14);g.fillText(String(cm),4,14);}
if(hasTruth){hist('hist1',ok.map(function(s){return s.err_p*1e6;}),'\u00b5m','Position error after rigid alignment to the truth');
 hist('hist2',ok.map(function(s){return s.err_o*180/Math.PI;}),'deg','Orientation error');}
else{hist('hist1',ok.map(function(s){return s.std_p*1e6;}),'\u00b5m','Reported position std (root of the covariance trace)');
 hist('hist2',ok.map(function(s){return s.std_o*180/Math.PI;}),'deg','Reported orientation std');}
// Sensor table
var tb=document.getElementById('sensors'),head=['id','status','fault','x (mm)','y (mm)','z (mm)','pos std (\u00b5m)','ori std (deg)'];
var hasCal=S.some(function(s){return !!s.calibration;});
if(hasTruth)head=head.concat(['pos err (\u00b5m)','ori err (deg)','err / std']);
if(hasCal)head=head.concat(['gains','gain std (%)','axis tilt (deg)','axis std (deg)']);
var tr0=document.createElement('tr');head.forEach(function(h){var th=document.createElement('th');th.textContent=h;tr0.appendChild(th);});tb.appendChild(tr0);
S.forEach(function(s){var tr=document.createElement('tr');var okk=s.status==='ok';
 var cells=[s.id,s.status,(s.faults||[]).join(' '),okk?fmt(s.est[0]*1e3,2):'–',okk?fmt(s.est[1]*1e3,2):'–',okk?fmt(s.est[2]*1e3,2):'–',fmt(s.std_p*1e6,1),fmt(s.std_o*180/Math.PI,4)];
 if(hasTruth)cells=cells.concat([fmt(s.err_p*1e6,1),fmt(s.err_o*180/Math.PI,4),fmt(s.err_p/s.std_p,2)]);
 if(hasCal){var c=s.calibration;var j=function(a,f,d){return c?a.map(function(v){return fmt(v*f,d);}).join(' '):'–';};
  cells=cells.concat([c?j(c.gains,1,4):'–',c?j(c.gain_std,100,2):'–',c?j(c.axis_tilt,180/Math.PI,3):'–',c?j(c.axis_std,180/Math.PI,3):'–']);}
 cells.forEach(function(v,i){var td=document.createElement('td');td.textContent=v;if((i===1&&!okk)||(i===2&&v))td.className='bad';tr.appendChild(td);});tb.appendChild(tr);});
draw();
document.body.dataset.errors=errors;
document.body.dataset.status='rendered';
})();
</script>
</body></html>
)PAGE";

}  // namespace opmloc::report_detail
