"""Summarises eval/realism_campaign.sh: median / worst of each figure per case and profile, and
per lab run the claimed sigma along and across the heading by zone and the NEES of the tour.
usage: python3 eval/realism_summary.py results.jsonl [OUT/lab-*.sigma.tsv ...]"""
import json, statistics as st, math, sys, glob
rows=[json.loads(l) for l in open(sys.argv[1]) if l.strip()]
def g(r, path):
    d=r
    for k in path.split('.'):
        if d is None: return None
        d=d.get(k) if isinstance(d,dict) else None
    return d
cases={}
for r in rows:
    if r['case']=='done': continue
    cases.setdefault((r['case'],r['profile']),[]).append(r)
def agg(vals, worst=max):
    vals=[v for v in vals if v is not None]
    if not vals: return '-'
    return f"{st.median(vals):.3g} / {worst(vals):.3g}"
metrics={
 'stationary':[('final_error_mm',lambda r:g(r,'r.final_error_m')*1e3),('final_heading_deg',lambda r:abs(g(r,'r.final_heading_error_deg'))),('max_error_mm',lambda r:g(r,'r.max_error_m')*1e3)],
 'f8':[('rpe_pct',lambda r:g(r,'r.rpe_10s_pct')),('rpe_deg_10m',lambda r:g(r,'r.rpe_deg_per_10m')),('online_pct',lambda r:g(r,'r.online.rpe_10s_pct')),('online_deg',lambda r:g(r,'r.online.rpe_deg_per_10m')),('ate_mm',lambda r:g(r,'r.ate_rmse_m')*1e3),('max_mm',lambda r:g(r,'r.max_error_m')*1e3),('gated',lambda r:g(r,'r.rejections.gated')),('widened',lambda r:g(r,'r.accepted.lidar_widened'))],
}
for (case,prof),rs in sorted(cases.items()):
    seeds=[r['seed'] for r in rs]
    if case=='calibrate':
        for r in rs:
            print(case, prof, r['seed'], [round(x,2) for x in g(r,'r.wheel_error_pct_of_effective') or []], {k:round(v,2) for k,v in (g(r,'r.mount_error') or {}).items()})
        continue
    kind='stationary' if case.startswith('stationary') else 'f8'
    out=[f"{name} {agg([f(r) for r in rs])}" for name,f in metrics[kind]]
    if case.startswith('lab'):
        out.append(f"final_mm {agg([g(r,'r.final_error_m')*1e3 for r in rs])}")
        out.append(f"final_pct_of_path {agg([g(r,'r.final_error_m')/126.0*100 for r in rs])}")
    print(f"{case:28s} {prof:9s} n={len(rs)} | "+' | '.join(out))

def _corridor(paths):
    def wh(k):  # two-sided 95% bounds of a chi-square(k) / samples
        q=lambda z: k*(1-2/(9*k)+z*math.sqrt(2/(9*k)))**3
        return q(-1.959964), q(1.959964)
    for path in paths:
        rows=[l.split('\t') for l in open(path).read().strip().split('\n')[1:]]
        rows=[[float(x) for x in r] for r in rows]
        def zone(x,y):
            if y < -2.6: return 'corridor'
            if x < -3.8 and y > 2.5: return 'pen'
            return 'room'
        z={}
        for r in rows:
            t,x,y,ea,ec,ed,sa,sc,sd,n=r[:10]
            z.setdefault(zone(x,y),[]).append(r)
        out=[]
        for name in ['pen','room','corridor']:
            rs=z.get(name,[])
            if not rs: continue
            out.append(f"{name}: sigma_along med {st.median([r[6] for r in rs])*1e3:.1f} mm, sigma_across med {st.median([r[7] for r in rs])*1e3:.1f} mm, |err_along| med {st.median([abs(r[3]) for r in rs])*1e3:.1f} mm")
        ns=[r[9] for r in rows if not math.isnan(r[9])]
        lo,hi=wh(3*len(ns))
        # The position's (2 dof) and the heading's (1 dof) shares, where the table has them.
        parts=''
        if rows and len(rows[0]) >= 12:
            pos=[r[10] for r in rows if not math.isnan(r[10])]
            head=[r[11] for r in rows if not math.isnan(r[11])]
            plo,phi=wh(2*len(pos)); hlo,hhi=wh(len(head))
            parts=(f" | position {st.mean(pos):.2f} [{plo/len(pos):.2f}, {phi/len(pos):.2f}],"
                   f" heading {st.mean(head):.2f} [{hlo/len(head):.2f}, {hhi/len(head):.2f}]")
        print(path.split('/')[-1], '|', ' | '.join(out), f"| NEES mean {st.mean(ns):.2f} over {len(ns)} s, 95% bounds [{lo/len(ns):.2f}, {hi/len(ns):.2f}]"+parts)

_corridor(sys.argv[2:])
